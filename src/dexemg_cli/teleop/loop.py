"""The fixed-rate control loop: read EMG, update the model, make it safe, send, log.

One tick (default every 20 ms):
  1. read whatever EMG (and wrist) chunks arrived, without waiting; NaN/inf values become 0
     and values beyond the input limit are clipped (`teleop.guards`), counted and logged;
  2. push the new samples through the model (streaming: constant work per tick; window: the
     published sliding window, newest frames executed) under `torch.inference_mode`;
     frames that are non-finite or far outside the joint limits are rejected: the pose is held
     (the watchdog's hold path) and the model restarts from the commanded pose;
  3. optional exponential smoothing across consecutive predictions;
  3b. with a model that decodes grip effort: closure beyond the decoded pose for the fingers
     in contact (`teleop.effort`), so everything after it bounds it like any pose;
  4. the safety layer (watchdog, joint limits, velocity/acceleration bounds, collisions);
  5. send the command with the hand base pose, then log it and update the panel.
Time comes from an injectable `Clock`, so tests run the loop on simulated time, deterministically.
Buffers are allocated once; the per-tick path only fills them.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np

from dexemg_cli.clock import Clock, SystemClock
from dexemg_cli.devices.base import Chunk, Source
from dexemg_cli.devices.quality import StreamChecker, StreamFindings
from dexemg_cli.errors import DexemgError
from dexemg_cli.teleop.config import TeleopConfig
from dexemg_cli.teleop.effort import EffortMapper
from dexemg_cli.teleop.guards import EmgGuard, PoseGuard
from dexemg_cli.teleop.latch import GraspLatch
from dexemg_cli.teleop.outputs import STATE_NAMES, TeleopLog
from dexemg_cli.teleop.robot_output import EffortOutput, RobotOutput, joint_state_reader
from dexemg_cli.teleop.safety import (
    ChannelQuality,
    SafetyCounters,
    SafetyLayer,
    SignalMonitor,
    WatchdogState,
)
from dexemg_cli.teleop.wrist import WristMapper

_STATE_CODE = {WatchdogState(name): i for i, name in enumerate(STATE_NAMES)}
log = logging.getLogger(__name__)


class Predictor(Protocol):
    """`dexemg_cli.model.StreamingPredictor` / `WindowPredictor`.

    effort: after each `push`, the (m,) grip effort in [0, 1] (1 = the user's maximal
    squeeze) of the m frames it returned, or None for a model without an effort output.
    """

    effort: np.ndarray | None

    def push(self, emg_uV: np.ndarray) -> np.ndarray: ...

    def reset(self, theta0_rad: np.ndarray | None = None) -> None: ...


def choose_threads(requested: int = 0) -> int:
    """Torch intra-op threads for the tick (0 = auto = 1).

    A batch-1 update of this small network gains nothing from a second thread: on 2 cores
    the 2-thread update was slower at the median and stalled for hundreds of ms at p99 whenever
    the other core was busy (benchmarks/teleop/teleop_latency.py). One thread also leaves a core for
    the output, the log and the panel.
    """
    import torch

    threads = requested if requested > 0 else 1
    torch.set_num_threads(threads)
    return threads


class ExpSmoother:
    """Exponentially weighted average over successive predictions: w_i = exp(−m·i) for the
    frame i steps old, normalised (the temporal-ensembling weights of action-chunk policies)."""

    def __init__(self, m: float, joints: int) -> None:
        self._decay = float(np.exp(-m))
        self._sum = np.zeros(joints)
        self._weight = 0.0
        self.value = np.zeros(joints)

    def reset(self) -> None:
        self._sum[:] = 0.0
        self._weight = 0.0

    def update(self, frame: np.ndarray) -> np.ndarray:
        self._sum *= self._decay
        self._sum += frame
        self._weight = self._weight * self._decay + 1.0
        np.divide(self._sum, self._weight, out=self.value)
        return self.value


class _Series:
    """A growable int64 array (doubling, so allocation is rare and amortised)."""

    def __init__(self, capacity: int) -> None:
        self.data = np.zeros(max(16, capacity), np.int64)
        self.n = 0

    def append(self, value: int) -> None:
        if self.n == len(self.data):
            self.data = np.concatenate([self.data, np.zeros_like(self.data)])
        self.data[self.n] = value
        self.n += 1

    def view(self) -> np.ndarray:
        return self.data[:self.n]


def _pct_ms(values_ns: np.ndarray, q: float) -> float:
    return float(np.percentile(values_ns, q) / 1e6) if len(values_ns) else float("nan")


class EffortStats:
    """Running totals of the decoded effort and the closure it added (one entry per tick with
    new frames): mean, peak, and the share of ticks above thresholds, without storing it."""

    def __init__(self) -> None:
        self.frames = 0
        self.sum = 0.0
        self.peak = 0.0
        self.above_half = 0
        self.closing = 0  # ticks whose command got closure beyond the decoded pose
        self.closure_peak_rad = 0.0

    def add(self, effort: float, closure_rad: float) -> None:
        self.frames += 1
        self.sum += effort
        self.peak = max(self.peak, effort)
        self.above_half += effort >= 0.5
        self.closing += closure_rad > 0.0
        self.closure_peak_rad = max(self.closure_peak_rad, closure_rad)

    def as_dict(self, rejected: int, mapped: bool) -> dict[str, Any]:
        n = max(self.frames, 1)
        return {"ticks": self.frames, "mean": round(self.sum / n, 4), "max": round(self.peak, 4),
                "share_above_0_5": round(self.above_half / n, 4), "mapped": mapped,
                "closing_ticks": self.closing,
                "closure_max_rad": round(self.closure_peak_rad, 4), "rejected": rejected}


@dataclass(frozen=True)
class TeleopStatus:
    """A snapshot for the live panel."""

    elapsed_s: float
    ticks: int
    tick_rate_hz: float
    missed_ticks: int
    latency_ms: tuple[float, float, float]  # sample arrival → command: p50, p95, p99 (recent)
    update_ms: tuple[float, float]  # model update per tick: p50, p99 (recent)
    watchdog: WatchdogState
    stalled_ms: float
    channels: list[ChannelQuality]
    counters: SafetyCounters
    wrist_calibrated: bool
    wrist_seen: bool


@dataclass(frozen=True)
class TeleopSummary:
    """What a run did, for the CLI and the benchmark."""

    ticks: int
    missed_ticks: int
    duration_s: float
    frames: int
    samples: int
    update_ms_p50: float
    update_ms_p99: float
    tick_ms_p50: float
    tick_ms_p99: float
    latency_ms_p50: float
    latency_ms_p99: float
    counters: SafetyCounters
    states: dict[str, int] = field(default_factory=dict)  # ticks per watchdog state
    signal: StreamFindings | None = None  # measured EMG rate, flat/stuck channels
    latch: dict[str, int] | None = None  # the grasp latch's counts (`GraspLatch.stats`); None: off
    update_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64), repr=False)
    # CPU time of the same updates (this thread only): separates compute from preemption.
    update_cpu_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64), repr=False)
    latency_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64), repr=False)
    # decoded grip effort over the run (`EffortStats.as_dict`); None: the model has none
    effort: dict[str, Any] | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "ticks": self.ticks, "missed_ticks": self.missed_ticks,
            "duration_s": round(self.duration_s, 3), "frames": self.frames,
            "samples": self.samples,
            "update_ms_p50": self.update_ms_p50, "update_ms_p99": self.update_ms_p99,
            "tick_ms_p50": self.tick_ms_p50, "tick_ms_p99": self.tick_ms_p99,
            "latency_ms_p50": self.latency_ms_p50, "latency_ms_p99": self.latency_ms_p99,
            "clamped": self.counters.clamped, "rate_limited": self.counters.rate_limited,
            "collisions_rejected": self.counters.collisions_rejected,
            "collision_fallbacks": self.counters.collision_fallbacks,
            "collision_qp_failures": self.counters.collision_qp_failures,
            "emg_nonfinite": self.counters.emg_nonfinite,
            "emg_clipped": self.counters.emg_clipped,
            "predictions_rejected": self.counters.predictions_rejected,
            "nonfinite_blocked": self.counters.nonfinite_blocked,
            "wrist_rejected": self.counters.wrist_rejected,
            "states": self.states,
            **({"emg_signal": self.signal.as_dict()} if self.signal else {}),
            **({"effort": self.effort} if self.effort is not None else {}),
            **({"latch": self.latch} if self.latch is not None else {}),
        }


class TeleopLoop:
    """Drives one output from one EMG source (and optionally a wrist source).

    robot_joint_names: the order commands are sent in; model_joint_names: the order the
    predictor's frames come in (mapped by name; robot joints the model lacks stay at rest).
    """

    def __init__(
        self,
        predictor: Predictor,
        model_joint_names: Sequence[str],
        emg_channels: int,
        emg_rate_hz: float,
        safety: SafetyLayer,
        emg_source: Source,
        output: RobotOutput,
        cfg: TeleopConfig,
        clock: Clock | None = None,
        wrist_source: Source | None = None,
        wrist_mapper: WristMapper | None = None,
        log: TeleopLog | None = None,
        on_status: Callable[[TeleopStatus], None] | None = None,
        status_interval_s: float = 0.25,
        calibrate_wrist: bool = False,
        signal_checks: bool = True,
    ) -> None:
        self.predictor = predictor
        self.safety = safety
        self.emg_source = emg_source
        self.wrist_source = wrist_source
        self.output = output
        self.cfg = cfg
        self.clock = clock or SystemClock()
        self.log = log
        self.on_status = on_status
        self.joint_names = safety.joint_names
        self.emg_channels = int(emg_channels)
        self.emg_rate_hz = float(emg_rate_hz)
        index = {n: i for i, n in enumerate(self.joint_names)}
        unknown = [n for n in model_joint_names if n not in index]
        if unknown:
            raise DexemgError(
                f"the model predicts joints the robot does not have: {', '.join(unknown[:4])}"
                f"{' …' if len(unknown) > 4 else ''}; train on this robot's joint targets"
            )
        self._robot_idx = np.array([index[n] for n in model_joint_names], np.intp)
        full_scale = cfg.signal.full_scale_uV
        self.emg_guard = EmgGuard(full_scale if full_scale > 0 else cfg.signal.max_input_uV)
        self.pose_guard = PoseGuard(safety.limiter.lower_rad[self._robot_idx],
                                    safety.limiter.upper_rad[self._robot_idx],
                                    cfg.safety.prediction_tolerance_rad)
        self._warned: set[str] = set()
        self._tick_nonfinite = 0
        self._tick_clipped = 0
        self.period_ns = int(round(1e9 / cfg.loop.rate_hz))
        self._dt_s = self.period_ns / 1e9
        self._status_ns = int(status_interval_s * 1e9)
        # Staging for the EMG of one tick; grows only if a burst exceeds it (rare).
        self._emg_buf = np.zeros((max(64, int(emg_rate_hz * 0.2)), self.emg_channels), np.float32)
        joints = len(self.joint_names)
        self._target = safety.rest_rad.copy()
        self._model_order = np.zeros(len(self._robot_idx))
        self._have_target = False
        self._smoother = ExpSmoother(cfg.loop.smoothing, joints) if cfg.loop.smoothing > 0 else None
        # the grasp latch (`teleop.latch`, off by default): on the decoded target, before safety
        self.latch = GraspLatch(cfg.latch, self.joint_names) if cfg.latch.enabled else None
        self.monitor = SignalMonitor(self.emg_channels, self.emg_rate_hz, cfg.signal)
        self.checker = StreamChecker(self.emg_rate_hz, self.emg_channels, cfg.signal.flat_std_uV)
        # the EMG rate and flat/stuck channel checks; off where the input stream is not EMG
        # (the simulator's glove row streams keypoints through the same loop)
        self.signal_checks = signal_checks
        self.wrist_mapper = wrist_mapper or WristMapper(cfg.wrist)
        self._calibrate_pending = calibrate_wrist
        self._T_world_hand: np.ndarray | None = None
        self._last_state = WatchdogState.WAITING
        # Whole-run series for the summary; the panel reads their last `_recent` entries.
        self._recent = 256
        self._recent_tick_t = np.zeros(self._recent, np.int64)
        self.ticks = 0
        self.missed_ticks = 0
        self.frames = 0
        self.samples = 0
        self._states = {s.value: 0 for s in WatchdogState}
        self._checked_first_chunk = False
        self._last_seq: int | None = None
        self.dropped_chunks = 0
        self._update_series = _Series(1024)
        self._update_cpu_series = _Series(1024)
        self._latency_series = _Series(1024)
        self._tick_series = _Series(1024)
        # Decoded grip effort (a model with an effort output): mapped onto the command before
        # the safety layer when cfg.effort.enabled, and sent to outputs that take it.
        lim = safety.limiter
        self.effort = EffortMapper(cfg.effort, self.joint_names, lim.lower_rad, lim.upper_rad,
                                   self._dt_s)
        self.effort_stats = EffortStats()
        self._has_effort = False
        self._send_effort = output.send_effort if isinstance(output, EffortOutput) else None
        # the effort's grip-torque bound reads the robot's measured joints (`teleop.effort`)
        self._measured = joint_state_reader(output) if cfg.effort.torque_bound else None
        if cfg.effort.enabled and cfg.effort.torque_bound and self._measured is None:
            raise DexemgError(
                "effort.torque_bound needs the robot's measured joint angles and this output "
                "does not report them; use --robot sim, or set [effort] torque_bound = false")

    # -- controls -------------------------------------------------------------------------
    def request_calibration(self) -> None:
        """Calibrate the wrist on the next tracker pose (the `c` key)."""
        self._calibrate_pending = True

    # -- per tick -------------------------------------------------------------------------
    def _check_chunk(self, chunk: Chunk) -> None:
        values = chunk.values
        if values.ndim != 2 or values.shape[1] != self.emg_channels:
            raise DexemgError(
                f"EMG source gives {values.shape[-1] if values.ndim else 0} channels but the "
                f"model expects {self.emg_channels}"
            )
        if chunk.rate_hz and abs(chunk.rate_hz - self.emg_rate_hz) > 0.01 * self.emg_rate_hz:
            raise DexemgError(
                f"EMG source runs at {chunk.rate_hz:g} Hz but the model was trained at "
                f"{self.emg_rate_hz:g} Hz; resample the source or use a matching model"
            )
        self._checked_first_chunk = True

    def _gather_emg(self, now_ns: int) -> tuple[int, int]:
        """Copy all arrived EMG into the staging buffer; returns (samples, newest sample t_ns)."""
        chunks = self.emg_source.read(0.0)
        n = 0
        newest_ns = -1
        nonfinite = 0
        usable = False
        for chunk in chunks:
            if chunk.kind != "emg":
                continue
            if not self._checked_first_chunk:
                self._check_chunk(chunk)
            k = len(chunk.values)
            if k == 0:
                continue
            if n + k > len(self._emg_buf):
                grown = np.zeros((2 * (n + k), self.emg_channels), np.float32)
                grown[:n] = self._emg_buf[:n]
                self._emg_buf = grown
            block = self._emg_buf[n:n + k]
            block[:] = chunk.values
            bad, ok = self.emg_guard.zero_nonfinite(block)
            if self.signal_checks:
                for message in self.checker.push(chunk.t_ns, block):
                    self._signal_warning(int(chunk.t_ns[-1]), message)
            nonfinite += bad
            usable |= ok
            n += k
            newest_ns = int(chunk.t_ns[-1])
            if self._last_seq is not None and chunk.seq > self._last_seq + 1:
                self.dropped_chunks += chunk.seq - self._last_seq - 1
            self._last_seq = chunk.seq
            if self.log is not None:  # as received, NaN/inf stored as 0 (as `record` does)
                self.log.emg(replace(chunk, values=block.copy()) if bad else chunk)
        self._tick_nonfinite = nonfinite
        self._tick_clipped = 0
        if nonfinite:
            self.safety.counters.emg_nonfinite += nonfinite
            self._warn_once("nonfinite", "EMG contains NaN/inf values: given to the model as 0 "
                            "and counted (emg_nonfinite in /teleop/stats)")
        if n:
            clipped = self.emg_guard.clip(self._emg_buf[:n])
            if clipped:
                self._tick_clipped = clipped
                self.safety.counters.emg_clipped += clipped
                self._warn_once("clipped", f"EMG beyond ±{self.emg_guard.limit_uV:g} µV: "
                                "clipped and counted (emg_clipped in /teleop/stats)")
            if not usable:  # nothing but NaN/inf: no data arrived, as for a stall
                n, newest_ns = 0, -1
            self.monitor.push(self._emg_buf[:n])
        return n, newest_ns

    def _signal_warning(self, t_ns: int, message: str) -> None:
        """A rate or flat/stuck finding (each said once by the checker): logged, and kept in
        the teleop log's /teleop/events."""
        log.warning(message)
        if self.log is not None:
            self.log.event(t_ns, "signal", message)

    def _warn_once(self, key: str, message: str) -> None:
        if key not in self._warned:  # once per run: the counters carry the rest
            self._warned.add(key)
            log.warning(message)

    def _read_wrist(self) -> None:
        if self.wrist_source is None:
            return
        chunks = self.wrist_source.read(0.0)
        if not chunks:
            return
        last = chunks[-1]
        value = np.asarray(last.values[-1], np.float64)
        norm = float(np.linalg.norm(value[3:7])) if value.shape == (7,) else 0.0
        if not (np.all(np.isfinite(value)) and norm > 1e-6):
            # A lost-tracking sample (NaN, zero quaternion): keep the last base pose.
            self.safety.counters.wrist_rejected += 1
            self._warn_once("wrist", "wrist tracker sent an invalid pose: the hand base pose "
                            "is kept (wrist_rejected)")
            return
        T_tracker = self.wrist_mapper.tracker_matrix(value)
        if self._calibrate_pending:
            self.wrist_mapper.calibrate(T_tracker)
            self._calibrate_pending = False
        self._T_world_hand = self.wrist_mapper.hand_pose(T_tracker)
        if self.log is not None:
            self.log.wrist(int(last.t_ns[-1]), value)

    def tick(self, now_ns: int) -> WatchdogState:
        """One control step at host time `now_ns`: read, decode, make safe, send, log."""
        p0 = time.perf_counter_ns()
        n, newest_ns = self._gather_emg(now_ns)
        if n and self._last_state == WatchdogState.REST:
            self._restart_after_stall()
        new_frame = False
        rejected = False
        update_ns = -1
        effort = None
        if n:
            frames, update_ns = self._update_model(n)
            effort = self.predictor.effort
            if len(frames):
                rejected = not self.pose_guard.accepts(frames)
                if rejected:
                    self._reject_prediction()
                else:
                    self._take_frames(frames, effort)
                    new_frame = True
            if not rejected:
                self.safety.watchdog.feed(now_ns)
        target, mapped = self._decoded_target(now_ns)
        state = self.safety.step(target, now_ns, self._dt_s, rejected=rejected)
        self._last_state = state
        self._states[state.value] += 1
        self._read_wrist()
        command = self.safety.command_rad
        t_cmd_ns, closure_rad = self._publish(command, mapped)
        tick_ns = time.perf_counter_ns() - p0
        latency_ns = self._record_latency(t_cmd_ns, newest_ns, tick_ns)
        self._tick_series.append(tick_ns)
        if self.log is not None:
            self._log_tick(self.log, t_cmd_ns, command, now_ns, state, n, new_frame, rejected,
                           latency_ns, update_ns, tick_ns)
            if new_frame and effort is not None:
                self.log.effort(t_cmd_ns, self.effort.effort, self.effort.smoothed, closure_rad,
                                self.effort.contact if mapped else None)
        if new_frame and effort is not None:
            self.effort_stats.add(self.effort.effort, closure_rad)
        self._recent_tick_t[self.ticks % self._recent] = now_ns
        self.ticks += 1
        return state

    def _restart_after_stall(self) -> None:
        """After a long stall the carried state is stale: restart from the commanded pose."""
        self.predictor.reset(self._current_in_model_order())
        if self._smoother is not None:
            self._smoother.reset()
        self.effort.reset()
        if self.latch is not None:  # a grasp latched before the stall is not held after it
            self.latch.reset()

    def _update_model(self, n: int) -> tuple[np.ndarray, int]:
        """Push this tick's n samples through the model; returns (frames, update wall ns).
        The timing brackets enclose the model update and nothing else."""
        c0 = time.thread_time_ns()
        u0 = time.perf_counter_ns()
        frames = self.predictor.push(self._emg_buf[:n])
        update_ns = time.perf_counter_ns() - u0
        self._update_cpu_series.append(time.thread_time_ns() - c0)
        self._update_series.append(update_ns)
        self.samples += n
        return frames, update_ns

    def _take_frames(self, frames: np.ndarray, effort: np.ndarray | None) -> None:
        """Accepted frames become the target (smoothed across them if smoothing is on);
        their effort feeds the effort mapper."""
        m = len(frames)
        self.frames += m
        if self._smoother is not None:
            for i in range(m):
                smoothed = self._smoother.update(np.asarray(frames[i], np.float64))
            self._target[self._robot_idx] = smoothed
        else:
            self._target[self._robot_idx] = frames[m - 1]
        self._have_target = True
        if effort is not None:
            self.effort.update(effort)
            self._has_effort = True

    def _decoded_target(self, now_ns: int) -> tuple[np.ndarray | None, bool]:
        """The pose given to the safety layer (None: none yet), latched and then closed beyond
        the decoded pose by the effort mapper; and whether the effort was mapped."""
        target = self._target if self._have_target else None
        if target is not None and self.latch is not None:
            target = self.latch.apply(target, now_ns / 1e9)
        mapped = target is not None and self._has_effort and self.cfg.effort.enabled
        if mapped and target is not None:
            target = self.effort.apply(target)  # beyond the (latched) decoded pose
            if self._measured is not None:  # the grip's torque held to the decoded effort
                target = self.effort.bound(target, self._measured(self.joint_names))
        return target, mapped

    def _publish(self, command: np.ndarray, mapped: bool) -> tuple[int, float]:
        """Send the safe command with the hand base pose (and the effort to outputs that take
        it); returns (command t_ns, closure added beyond the decoded pose)."""
        t_cmd_ns = self.clock.now_ns()
        self.output.send(t_cmd_ns, self.joint_names, command, self._T_world_hand)
        if self.log is not None and self._T_world_hand is not None:
            self.log.hand_pose(t_cmd_ns, self._T_world_hand)
        closure_rad = self.effort.extra_rad if mapped else 0.0
        if self._has_effort and self._send_effort is not None:
            self._send_effort(t_cmd_ns, self.effort.effort, closure_rad)
        return t_cmd_ns, closure_rad

    def _record_latency(self, t_cmd_ns: int, newest_ns: int, tick_ns: int) -> int:
        """Sample arrival → command on the loop's clock, plus the compute this tick took (a
        simulated clock does not advance while the tick computes); -1 without new samples."""
        if newest_ns < 0:
            return -1
        latency_ns = max(0, t_cmd_ns - newest_ns)
        if not isinstance(self.clock, SystemClock):
            latency_ns += tick_ns
        self._latency_series.append(latency_ns)
        return latency_ns

    def _log_tick(self, teleop_log: TeleopLog, t_cmd_ns: int, command: np.ndarray, now_ns: int,
                  state: WatchdogState, n: int, new_frame: bool, rejected: bool, latency_ns: int,
                  update_ns: int, tick_ns: int) -> None:
        """The tick's command, new prediction and stats into the teleop log."""
        teleop_log.tick(
            t_cmd_ns, command, self._target if new_frame else None,
            tick=self.ticks, state=_STATE_CODE[state], samples=n, frames_total=self.frames,
            latency_ns=latency_ns, update_ns=update_ns, tick_ns=tick_ns,
            stalled_ns=self.safety.watchdog.stalled_ns(now_ns),
            collision_projected=self.safety.last_collision_changed,
            missed_ticks=self.missed_ticks, emg_nonfinite=self._tick_nonfinite,
            emg_clipped=self._tick_clipped, prediction_rejected=rejected,
        )

    def _reject_prediction(self) -> None:
        """Refuse this tick's frames: hold (via the safety layer) and restart the model's state
        from the commanded pose, so a poisoned recurrence cannot keep emitting garbage."""
        c = self.safety.counters
        c.predictions_rejected += 1  # each one also restarts the model
        self._warn_once("rejected", "the model produced a non-finite or out-of-range pose: "
                        "holding the pose and restarting the model (predictions_rejected)")
        self.predictor.reset(self._current_in_model_order())
        if self._smoother is not None:
            self._smoother.reset()
        self.effort.reset()
        self._have_target = False  # until a new frame: stay where the command is

    def _current_in_model_order(self) -> np.ndarray:
        self._model_order[:] = self.safety.command_rad[self._robot_idx]
        return self._model_order.copy()

    # -- run ------------------------------------------------------------------------------
    def status(self, now_ns: int, start_ns: int) -> TeleopStatus:
        k = min(self.ticks, self._recent)
        if k >= 2:
            t = np.sort(self._recent_tick_t[:k])
            rate = (k - 1) / max(1e-9, (t[-1] - t[0]) / 1e9)
        else:
            rate = 0.0
        lat = self._latency_series.view()[-self._recent:]
        upd = self._update_series.view()[-self._recent:]
        return TeleopStatus(
            elapsed_s=(now_ns - start_ns) / 1e9,
            ticks=self.ticks,
            tick_rate_hz=rate,
            missed_ticks=self.missed_ticks,
            latency_ms=(_pct_ms(lat, 50), _pct_ms(lat, 95), _pct_ms(lat, 99)),
            update_ms=(_pct_ms(upd, 50), _pct_ms(upd, 99)),
            watchdog=self._last_state,
            stalled_ms=self.safety.watchdog.stalled_ns(now_ns) / 1e6,
            channels=self.monitor.evaluate(),
            counters=self.safety.counters,
            wrist_calibrated=self.wrist_mapper.calibrated,
            wrist_seen=self._T_world_hand is not None,
        )

    def run(
        self,
        duration_s: float | None = None,
        max_ticks: int | None = None,
        stop: Callable[[], bool] | None = None,
    ) -> TeleopSummary:
        """Run until the duration or tick count is reached, the source is exhausted (replay),
        `stop()` returns true, or Ctrl-C. Starts and stops the sources; closes the log, not
        the output."""
        import torch

        choose_threads(self.cfg.loop.threads)
        # Series grow as needed; a long --duration must not preallocate gigabytes up front.
        expected = min(int((duration_s or 60.0) * self.cfg.loop.rate_hz) + 16, 1 << 20)
        self._update_series = _Series(expected)
        self._update_cpu_series = _Series(expected)
        self._latency_series = _Series(expected)
        self._tick_series = _Series(expected)
        self.emg_source.start()
        if self.wrist_source is not None:
            self.wrist_source.start()
        start_ns = self.clock.now_ns()
        end_ns = None if duration_s is None else start_ns + int(duration_s * 1e9)
        next_ns = start_ns
        next_status_ns = start_ns + self._status_ns
        try:
            with torch.inference_mode():
                while True:
                    now_ns = self.clock.now_ns()
                    if end_ns is not None and now_ns >= end_ns:
                        break
                    if max_ticks is not None and self.ticks >= max_ticks:
                        break
                    if self.emg_source.exhausted and self.ticks > 0:
                        break
                    if stop is not None and stop():
                        break
                    self.tick(now_ns)
                    # Off the command path: log flushes and the panel.
                    now_ns = self.clock.now_ns()
                    if self.on_status is not None and now_ns >= next_status_ns:
                        self.on_status(self.status(now_ns, start_ns))
                        next_status_ns = now_ns + self._status_ns
                    next_ns += self.period_ns
                    now_ns = self.clock.now_ns()
                    if now_ns >= next_ns + self.period_ns:
                        # Overran by whole periods: skip those slots rather than burst.
                        skipped = (now_ns - next_ns) // self.period_ns
                        self.missed_ticks += int(skipped)
                        next_ns += skipped * self.period_ns
                    # Never sleep past the end: at a slow rate a period outlasts --duration.
                    self.clock.sleep_until_ns(next_ns if end_ns is None else min(next_ns, end_ns))
        except KeyboardInterrupt:
            pass  # Ctrl-C (or SIGTERM via the log writer) is the normal way to end a live run
        finally:
            self.emg_source.stop()
            if self.wrist_source is not None:
                self.wrist_source.stop()
            if self.log is not None:
                findings = self.checker.findings()
                self.log.event(self.clock.now_ns(), "signal_summary",
                               "EMG rate and channel checks over the run",
                               signal=findings.as_dict())
                self.log.close()
        return self._summary((self.clock.now_ns() - start_ns) / 1e9)

    def _summary(self, duration_s: float) -> TeleopSummary:
        upd = self._update_series.view()
        lat = self._latency_series.view()
        tick = self._tick_series.view()
        return TeleopSummary(
            ticks=self.ticks,
            missed_ticks=self.missed_ticks,
            duration_s=duration_s,
            frames=self.frames,
            samples=self.samples,
            update_ms_p50=_pct_ms(upd, 50), update_ms_p99=_pct_ms(upd, 99),
            tick_ms_p50=_pct_ms(tick, 50), tick_ms_p99=_pct_ms(tick, 99),
            latency_ms_p50=_pct_ms(lat, 50), latency_ms_p99=_pct_ms(lat, 99),
            counters=self.safety.counters,
            states={k: v for k, v in self._states.items() if v},
            signal=self.checker.findings(),
            update_ns=upd.copy(),
            update_cpu_ns=self._update_cpu_series.view().copy(),
            latency_ns=lat.copy(),
            effort=(self.effort_stats.as_dict(self.effort.rejected, self.cfg.effort.enabled)
                    if self._has_effort else None),
            latch=None if self.latch is None else self.latch.stats(),
        )
