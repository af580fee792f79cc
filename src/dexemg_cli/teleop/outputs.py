"""Where commands go: the LSL and none outputs, `open_output` for them, and the MCAP log of
everything sent. The contract they follow is `teleop.robot_output.RobotOutput`.

A robot driver only needs the LSL outlet: one float32 sample per tick, one channel per joint,
channel labels = joint names (radians), plus a second `MoCap` outlet with the hand base pose
when a wrist tracker is used (channels `PositionX/Y/Z` m, `OrientationA–D` = w, x, y, z, the
convention the LSL wrist source reads), and an `Effort` outlet (channels `effort`, 0–1, and
`closure_rad`, the closure it added), which carries samples only with a model that decodes
effort.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dexemg_cli.devices.base import Chunk
from dexemg_cli.devices.lsl import MOCAP_CHANNELS, pose_to_mocap
from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.skeletons import FINGERS
from dexemg_cli.rotations import matrix_to_quat_xyzw
from dexemg_cli.teleop.robot_output import RobotOutput, check_command

LSL_JOINT_STREAM_TYPE = "JointTargets"
LSL_POSE_STREAM_TYPE = "MoCap"
LSL_EFFORT_STREAM_TYPE = "Effort"
POSE_CHANNELS = MOCAP_CHANNELS
EFFORT_CHANNELS = (("effort", "normalized"), ("closure_rad", "radians"))


class NoneOutput:
    """Sends nothing (dry runs, benchmarks); the MCAP log still records every command."""

    def send(self, t_ns: int, joint_names: Sequence[str], positions_rad: np.ndarray,
             T_world_hand: np.ndarray | None) -> None:
        check_command(joint_names, positions_rad, T_world_hand)

    def close(self) -> None:
        return None


class LslOutput:
    """LSL outlets of joint targets (one channel per joint, labelled by name) and hand pose.

    Timestamps are the command's host time mapped onto the LSL clock, so a subscriber can
    measure transport latency with `time_correction()`.
    """

    def __init__(
        self,
        joint_names: Sequence[str],
        rate_hz: float,
        name: str = "dexemg-joint-targets",
        source_id: str | None = None,
    ) -> None:
        import pylsl

        self._pylsl = pylsl
        self.joint_names = tuple(joint_names)
        self.source_id = source_id or f"dexemg-teleop-{int(time.time_ns()) & 0xFFFFFF:06x}"
        info = pylsl.StreamInfo(name, LSL_JOINT_STREAM_TYPE, len(self.joint_names), rate_hz,
                                "float32", self.source_id)
        channels = info.desc().append_child("channels")
        for joint in self.joint_names:
            ch = channels.append_child("channel")
            ch.append_child_value("label", joint)
            ch.append_child_value("unit", "radians")
            ch.append_child_value("type", "JointPosition")
        info.desc().append_child_value("manufacturer", "dexemg")
        self._joints = pylsl.StreamOutlet(info)
        pose_info = pylsl.StreamInfo(name + "-hand-pose", LSL_POSE_STREAM_TYPE, len(POSE_CHANNELS),
                                     rate_hz, "float32", self.source_id + "-pose")
        channels = pose_info.desc().append_child("channels")
        for label in POSE_CHANNELS:
            ch = channels.append_child("channel")
            ch.append_child_value("label", label)
            unit = "meters" if label.startswith("Position") else "quaternion"
            ch.append_child_value("unit", unit)
        self._pose = pylsl.StreamOutlet(pose_info)
        # Offset from the host's UNIX clock to LSL's clock, taken once.
        self._offset_s = pylsl.local_clock() - time.time()
        self._sample = np.zeros(len(self.joint_names), np.float32)
        self._pose_sample = np.zeros(len(POSE_CHANNELS), np.float32)
        # Opened here, not on the first effort: creating an outlet takes ~25 ms, more than a
        # control tick. A model without an effort output leaves it idle.
        effort_info = pylsl.StreamInfo(name + "-effort", LSL_EFFORT_STREAM_TYPE,
                                       len(EFFORT_CHANNELS), rate_hz, "float32",
                                       self.source_id + "-effort")
        channels = effort_info.desc().append_child("channels")
        for label, unit in EFFORT_CHANNELS:
            ch = channels.append_child("channel")
            ch.append_child_value("label", label)
            ch.append_child_value("unit", unit)
        self._effort: Any = pylsl.StreamOutlet(effort_info)
        self._effort_sample = np.zeros(len(EFFORT_CHANNELS), np.float32)

    def send_effort(self, t_ns: int, effort: float, closure_rad: float) -> None:
        """The decoded grip effort (0–1) and the closure it added this tick (rad), on the
        `Effort` outlet, stamped like the joint targets."""
        self._effort_sample[0] = effort
        self._effort_sample[1] = closure_rad
        self._effort.push_sample(self._effort_sample, t_ns / 1e9 + self._offset_s)

    def send(self, t_ns: int, joint_names: Sequence[str], positions_rad: np.ndarray,
             T_world_hand: np.ndarray | None) -> None:
        check_command(joint_names, positions_rad, T_world_hand)
        if tuple(joint_names) != self.joint_names:
            raise DexemgError("LSL output: the command's joint names differ from the outlet's")
        stamp = t_ns / 1e9 + self._offset_s
        self._sample[:] = positions_rad
        self._joints.push_sample(self._sample, stamp)
        if T_world_hand is not None:
            self._pose_sample[:] = pose_to_mocap(T_world_hand[:3, 3],
                                                 matrix_to_quat_xyzw(T_world_hand[:3, :3]))
            self._pose.push_sample(self._pose_sample, stamp)

    def close(self) -> None:
        # Outlets unregister when released.
        self._joints = None
        self._pose = None
        self._effort = None  # released: the outlet unregisters


def open_output(kind: str, joint_names: Sequence[str], rate_hz: float, view: bool = False,
                view_port: int = 8080) -> RobotOutput:
    """`lsl` or `none` → an output; view=True also mirrors it on a viser page.

    The simulator's output is not opened here: `dexemg_cli.sim.robot.SimRobot` provides it and
    the command layer passes it in (teleop does not depend on the simulator).
    """
    output: RobotOutput
    if kind == "none":
        output = NoneOutput()
    elif kind == "lsl":
        output = LslOutput(joint_names, rate_hz)
    elif kind == "sim":
        raise DexemgError("the sim output is provided by the simulator; open it with "
                          "dexemg_cli.sim.robot.SimRobot and pass it to the loop")
    else:
        raise DexemgError(f"unknown robot output {kind!r}; choose sim, lsl or none")
    if not view:
        return output
    from dexemg_cli.teleop.view import ViewedOutput

    try:
        return ViewedOutput(output, joint_names, rate_hz, port=view_port)
    except Exception:
        output.close()
        raise


STATE_NAMES = ("waiting", "ok", "hold", "rest")  # index = `state` code in the stats table
STATS_DTYPE = np.dtype([
    ("tick", np.int64), ("state", np.int8), ("samples", np.int32), ("frames_total", np.int64),
    ("latency_ns", np.int64), ("update_ns", np.int64), ("tick_ns", np.int64),
    ("stalled_ns", np.int64), ("collision_projected", np.bool_), ("missed_ticks", np.int64),
    ("emg_nonfinite", np.int32), ("emg_clipped", np.int32), ("prediction_rejected", np.bool_),
])


def _ms(value_ns: int) -> float | None:
    return None if value_ns < 0 else round(value_ns / 1e6, 4)


def _stats_payload(row: np.void) -> dict[str, Any]:
    """One tick's JSON; a time that does not exist yet is left out (its schema types it as a
    number, which viewers such as Foxglove need)."""
    payload = {
        "tick": int(row["tick"]), "state": STATE_NAMES[int(row["state"])],
        "samples": int(row["samples"]), "frames_total": int(row["frames_total"]),
        "latency_ms": _ms(int(row["latency_ns"])), "update_ms": _ms(int(row["update_ns"])),
        "tick_ms": _ms(int(row["tick_ns"])), "stalled_ms": _ms(int(row["stalled_ns"])),
        "collision_projected": bool(row["collision_projected"]),
        "missed_ticks": int(row["missed_ticks"]),
        "emg_nonfinite": int(row["emg_nonfinite"]), "emg_clipped": int(row["emg_clipped"]),
        "prediction_rejected": bool(row["prediction_rejected"]),
    }
    return {k: v for k, v in payload.items() if v is not None}


class TeleopLog:
    """Everything the loop received and sent, in a session MCAP.

    Topics: /emg/raw (input, as received), /wrist/pose (tracker input), /model/prediction (the
    model's pose before safety), /teleop/command (what was sent), /teleop/hand_pose (the hand
    base pose sent with each command when a wrist tracker is used: the tracker mapped through
    the tracker-to-hand offset and the calibration, in the robot's world), /teleop/stats (one
    JSON per tick: latency, update time, watchdog state, safety interventions), /teleop/events
    (one-off findings: EMG rate against the declared one, flat or stuck channels), /model/effort
    (the decoded grip effort and the closure it added, with a model that has an effort output;
    one JSON per tick with new frames). Commands, hand poses, stats and effort are buffered in
    preallocated arrays and written every `flush_ticks` ticks, off the command path.
    """

    def __init__(
        self,
        path: str | Path,
        metadata: dict[str, Any],
        joint_names: Sequence[str],
        flush_ticks: int = 50,
        force: bool = False,
    ) -> None:
        from dexemg_cli.session import SessionWriter

        self.path = Path(path)
        if self.path.suffix != ".mcap":
            raise DexemgError(f"the teleop log must be an .mcap file, got {self.path}")
        # The writer refuses an existing output without force, and a second writer.
        self._writer = SessionWriter(self.path, metadata=metadata, force=force)
        self._writer.__enter__()
        self.joint_names = list(joint_names)
        j = len(self.joint_names)
        self._cap = max(1, int(flush_ticks))
        self._t_ns = np.zeros(self._cap, np.int64)
        self._cmd = np.zeros((self._cap, j), np.float64)
        self._pred_t_ns = np.zeros(self._cap, np.int64)
        self._pred = np.zeros((self._cap, j), np.float64)
        self._n = 0
        self._n_pred = 0
        # Per-tick statistics, one column per field (JSON is built at flush time).
        self._stats = np.zeros(self._cap, dtype=STATS_DTYPE)
        self._closed = False
        self._event_last_ns = -1
        self._effort_t_ns = np.zeros(self._cap, np.int64)
        self._effort = np.zeros((self._cap, 3), np.float64)  # effort, smoothed, closure_rad
        self._effort_contact = np.zeros((self._cap, len(FINGERS)), np.bool_)
        self._effort_mapped = np.zeros(self._cap, np.bool_)
        self._n_effort = 0
        self._hand_t_ns = np.zeros(self._cap, np.int64)
        self._hand_T = np.zeros((self._cap, 4, 4), np.float64)
        self._n_hand = 0

    def emg(self, chunk: Chunk) -> None:
        with self._refused_write():
            self._writer.write_emg(int(chunk.t_ns[0]), np.asarray(chunk.values, np.float32),
                                   float(chunk.rate_hz))

    def event(self, t_ns: int, event: str, message: str, **extra: Any) -> None:
        """A one-off finding (e.g. the EMG rate differs from the declared one) in
        /teleop/events; times never go backwards on the topic. After a refused write has
        ended the log, findings are no longer recorded (the run is stopping with that error)."""
        if self._closed:
            return
        t_ns = max(int(t_ns), self._event_last_ns + 1)
        self._event_last_ns = t_ns
        with self._refused_write():
            self._writer.write_json("/teleop/events", t_ns,
                                    {"event": event, "message": message, **extra})

    def wrist(self, t_ns: int, value_xyz_xyzw: np.ndarray) -> None:
        with self._refused_write():
            self._writer.write_wrist_pose(int(t_ns), value_xyz_xyzw[:3], value_xyz_xyzw[3:7])

    @contextlib.contextmanager
    def _refused_write(self) -> Iterator[None]:
        """A write the operating system refuses (disk full) ends the log: the writer keeps the
        partial for `doctor --recover` and the run stops with one line saying so."""
        try:
            yield
        except OSError as exc:
            self._closed = True
            self._writer.__exit__(type(exc), exc, None)  # raises the one-line error
            raise

    def tick(self, t_ns: int, command_rad: np.ndarray, prediction_rad: np.ndarray | None,
             **stats: float | int | bool) -> None:
        """Record one tick (stats: the STATS_DTYPE fields; times in ns, −1 = none); writes
        happen when the buffer is full (see `flush`)."""
        i = self._n
        self._t_ns[i] = t_ns
        self._cmd[i] = command_rad
        row = self._stats[i]
        for key, value in stats.items():
            row[key] = value
        self._n += 1
        if prediction_rad is not None:
            self._pred_t_ns[self._n_pred] = t_ns
            self._pred[self._n_pred] = prediction_rad
            self._n_pred += 1
        if self._n == self._cap:
            self.flush()

    def effort(self, t_ns: int, effort: float, smoothed: float, closure_rad: float,
               contact: np.ndarray | None) -> None:
        """Record one tick's decoded effort (written with the tick's stats); contact: (5,) the
        digits in contact, or None when the mapping is off."""
        i = self._n_effort
        if i == self._cap:  # more effort rows than ticks cannot happen; never drop one
            self.flush()
            i = 0
        self._effort_t_ns[i] = t_ns
        self._effort[i] = (effort, smoothed, closure_rad)
        self._effort_mapped[i] = contact is not None
        if contact is not None:
            self._effort_contact[i] = contact
        self._n_effort += 1

    def hand_pose(self, t_ns: int, T_world_hand: np.ndarray) -> None:
        """Record the hand base pose sent with this tick's command (written at flush)."""
        i = self._n_hand
        if i == self._cap:  # more poses than ticks cannot happen; never drop one
            self.flush()
            i = 0
        self._hand_t_ns[i] = t_ns
        self._hand_T[i] = T_world_hand
        self._n_hand += 1

    @property
    def pending(self) -> int:
        return self._n

    def flush(self) -> None:
        with self._refused_write():
            self._flush()

    def _flush(self) -> None:
        w = self._writer
        if self._n:
            w.write_joint_positions_batch("/teleop/command", self._t_ns[:self._n].copy(),
                                          self.joint_names, self._cmd[:self._n].copy())
        if self._n_pred:
            k = self._n_pred
            w.write_joint_positions_batch("/model/prediction", self._pred_t_ns[:k].copy(),
                                          self.joint_names, self._pred[:k].copy())
        if self._n_hand:
            k = self._n_hand
            T = self._hand_T[:k]
            w.write_hand_pose_batch(self._hand_t_ns[:k].copy(), T[:, :3, 3].copy(),
                                    matrix_to_quat_xyzw(T[:, :3, :3]))
        for i in range(self._n):
            w.write_json("/teleop/stats", int(self._t_ns[i]), _stats_payload(self._stats[i]))
        for i in range(self._n_effort):
            e, smoothed, closure = (round(float(v), 6) for v in self._effort[i])
            payload: dict[str, Any] = {"effort": e, "smoothed": smoothed, "closure_rad": closure}
            if self._effort_mapped[i]:
                payload["fingers"] = [d for d, c in zip(FINGERS, self._effort_contact[i],
                                                        strict=True) if c]
            w.write_json("/model/effort", int(self._effort_t_ns[i]), payload)
        self._n = 0
        self._n_pred = 0
        self._n_effort = 0
        self._n_hand = 0

    def close(self, ok: bool = True) -> None:
        """Write what is buffered and finish the file (also after an error, so data survives)."""
        if self._closed:
            return
        self._closed = True
        self.flush()
        self._writer.__exit__(None, None, None)
