"""What an export reads: one session file (teleop log, simulated episode or recording) as
arrays, by topic, with its hand, task and judged outcome.

Why one loader for both exports: the ROS 2 bag and the LeRobot dataset must agree on which
topic is "commanded" and which is "measured", and on the hand's frame names.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.session.reader import EmgHeaders, JointPositions, Session, WristPoses

# Topics of a dexemg session file that the exports read.
COMMAND_TOPIC = "/teleop/command"  # what teleop sent, after the safety layer
TARGETS_TOPIC = "/robot/joint_targets"  # a retargeted recording's labels
MEASURED_TOPIC = "/robot/joint_state"  # a simulated episode's joint angles, from MuJoCo
PREDICTION_TOPIC = "/model/prediction"  # the model's pose before safety
SCENE_STATE_TOPIC = "/sim/qpos"  # a simulated episode's whole scene state (MuJoCo qpos)


@dataclass(frozen=True)
class ExportSource:
    """One session file as the exports see it.

    command: joint commands (teleop logs and episodes: /teleop/command; a retargeted recording:
    /robot/joint_targets), measured: joint angles the robot reached (simulated episodes), both
    (n, J) in `joint_names` order. emg_uV: (samples, channels), emg_t_ns per sample;
    emg_headers: one row per EMG packet as recorded. scene_state: a simulated episode's MuJoCo
    qpos after each command, one name per coordinate (what its camera video is rendered from).
    wrist: /wrist/pose as the file holds it (a teleop log's and a recording's tracker input; a
    simulated episode's hand base in the scene). hand_base: the hand base pose a teleop log sent
    with its commands (/teleop/hand_pose, robot world), empty elsewhere.
    """

    path: Path
    kind: str  # "teleop log", "simulated episode" or "recording"
    hand_side: str
    joint_names: tuple[str, ...]
    command: JointPositions | None
    measured: JointPositions | None
    prediction: JointPositions | None
    wrist: WristPoses
    emg_headers: EmgHeaders
    emg_t_ns: np.ndarray
    emg_uV: np.ndarray
    emg_rate_hz: float
    rate_hz: float | None  # the teleop loop's command rate, where the file says
    task: str
    success: bool | None  # the benchmark judge's verdict, where there is one
    episode: dict[str, Any]
    scene_state: JointPositions | None = None
    hand_base: WristPoses | None = None
    # the hand's fingerprint (hands.fingerprint) where the file records it: a teleop log's or
    # episode's driven hand, a recording's retarget hand; None for files older than that
    hand: dict[str, Any] | None = None

    @property
    def base_pose(self) -> WristPoses:
        """Where the hand's base link is: what teleop sent, for a teleop log that says; else
        /wrist/pose (an episode's measured scene wrist; a recording's tracker, or a log older
        than /teleop/hand_pose)."""
        if (self.kind == "teleop log" and self.hand_base is not None
                and len(self.hand_base.t_ns)):
            return self.hand_base
        return self.wrist

    @property
    def base_frame(self) -> str:
        """The hand's base link (its URDF root), the child frame of the wrist transform."""
        return f"{self.hand_side}_palm"

    @property
    def start_ns(self) -> int:
        times = [a.t_ns[0] for a in (self.command, self.measured) if a is not None and len(a.t_ns)]
        times += [self.emg_t_ns[0]] if len(self.emg_t_ns) else []
        return int(min(times)) if times else 0

    @property
    def end_ns(self) -> int:
        times = [a.t_ns[-1] for a in (self.command, self.measured) if a is not None
                 and len(a.t_ns)]
        times += [self.emg_t_ns[-1]] if len(self.emg_t_ns) else []
        return int(max(times)) if times else 0

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9


def _joints(session: Session, topic: str) -> JointPositions | None:
    if not session.has_topic(topic):
        return None
    joints = session.joint_positions(topic)
    return joints if len(joints.t_ns) else None


def _targets(session: Session) -> JointPositions | None:
    if not session.has_topic(TARGETS_TOPIC):
        return None
    t = session.joint_targets()
    return JointPositions(t.t_ns, t.names, t.positions_rad)


def _side(names: Sequence[str], metadata: dict[str, Any], path: Path) -> str:
    sides = {n.split("_", 1)[0] for n in names}
    if len(sides) == 1 and sides <= {"left", "right"}:
        return sides.pop()
    side = metadata.get("hand_side")
    if side in ("left", "right"):
        return str(side)
    raise DexemgError(f"{path}: cannot tell which hand it drives (joint names such as "
                      f"{names[0]!r}, no hand_side in its metadata)")


def _same_names(a: JointPositions, b: JointPositions, path: Path) -> None:
    if tuple(a.names) != tuple(b.names):
        raise DexemgError(f"{path}: the measured and commanded joints have different names; "
                          "the file is not a dexemg episode")


def load_source(path: str | os.PathLike[str]) -> ExportSource:
    """Read everything an export needs from one session file; DexemgError if it has no robot
    joints (a recording that was never retargeted) or is damaged."""
    path = Path(path)
    with Session(path) as session:
        meta = session.metadata
        command = _joints(session, COMMAND_TOPIC)
        measured = _joints(session, MEASURED_TOPIC)
        kind = "simulated episode" if measured is not None else "teleop log"
        if command is None:
            command = _targets(session)
            kind = "recording"
        if command is None:
            raise DexemgError(f"{path} has no robot joints (/teleop/command or "
                              "/robot/joint_targets): export a teleop log, a simulated episode "
                              f"or a retargeted session (`dexemg retarget {path}`)")
        if measured is not None:
            _same_names(command, measured, path)
        prediction = _joints(session, PREDICTION_TOPIC)
        scene_state = _joints(session, SCENE_STATE_TOPIC) if measured is not None else None
        wrist = session.wrist_poses()
        hand_base = session.hand_poses()
        headers = session.emg_headers()
        emg_t_ns, emg_uV = session.emg()
        rate = float(session.emg_rate_hz) if len(emg_t_ns) else 0.0
    episode: dict[str, Any] = e if isinstance(e := meta.get("episode"), dict) else {}
    teleop: dict[str, Any] = t if isinstance(t := meta.get("teleop"), dict) else {}
    success = episode.get("success")
    retarget: dict[str, Any] = r if isinstance(r := meta.get("retarget"), dict) else {}
    fingerprint = teleop.get("hand_fingerprint") if kind != "recording" else retarget.get("hand")
    return ExportSource(
        path=path, kind=kind, hand_side=_side(command.names, meta, path),
        joint_names=tuple(command.names), command=command, measured=measured,
        prediction=prediction, wrist=wrist, emg_headers=headers, emg_t_ns=emg_t_ns,
        emg_uV=emg_uV, emg_rate_hz=rate,
        rate_hz=float(teleop["rate_hz"]) if teleop.get("rate_hz") else None,
        task=str(episode.get("task") or ""),
        success=None if success is None else bool(success), episode=dict(episode),
        scene_state=scene_state, hand_base=hand_base,
        hand=fingerprint if isinstance(fingerprint, dict) else None,
    )


def expand_inputs(paths: Sequence[str | os.PathLike[str]]) -> list[Path]:
    """Files as given; a folder stands for the .mcap files directly inside it, sorted."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            out.extend(sorted(f for f in p.glob("*.mcap") if f.is_file()))
        elif not p.exists():
            raise DexemgError(f"{p}: no such file")
        else:
            out.append(p)
    if not out:
        raise DexemgError("no episodes to export: give teleop logs or simulated episodes "
                          "(.mcap files, or folders of them)")
    return out


def check_same_hand(sources: Sequence[ExportSource]) -> None:
    """One dataset, one hand: joint names (and so side and order) must agree, and so must the
    hands' fingerprints where the files record them (the same names on a hand whose joints turn
    another way are other poses)."""
    first = sources[0]
    for s in sources[1:]:
        if s.joint_names != first.joint_names:
            raise DexemgError(f"{s.path} drives other joints ({s.hand_side} hand, "
                              f"{len(s.joint_names)} joints) than {first.path} ({first.hand_side}"
                              f" hand, {len(first.joint_names)} joints); export each hand to "
                              "its own dataset")
    known = [s for s in sources if s.hand is not None]
    for s in known[1:]:
        a, b = known[0].hand or {}, s.hand or {}
        if a.get("digest") != b.get("digest"):
            raise DexemgError(f"{s.path} drives hand {b.get('name')!r} and {known[0].path} hand "
                              f"{a.get('name')!r}: same joint names, different joints (axes or "
                              "limits); export each hand to its own dataset")
