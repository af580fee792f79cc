"""The safety layer between the model and the robot: limits, motion bounds, collisions, watchdog.

Order per tick: the watchdog picks the target (model, held pose, or rest); the target is
clamped to the joint limits; the motion limiter moves toward it within per-joint velocity and
acceleration bounds (braking early enough to stop at the target); the result is projected out
of self-collision (`teleop.projector`). A command that leaves this layer is always finite,
within limits and never in collision: a rejected or non-finite model target takes the hold
path the watchdog uses for a stall, and a stage whose output is not finite is undone (the
previous command is kept). Signal checks run beside it and only warn.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol

import numpy as np

from dexemg_cli.devices.quality import emg_quality
from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.coupling import Coupler, Coupling
from dexemg_cli.teleop.config import SafetyConfig, SignalConfig, WatchdogConfig


class WatchdogState(StrEnum):
    WAITING = "waiting"  # no EMG yet: stay at rest
    OK = "ok"
    HOLD = "hold"  # EMG stalled ≥ hold_after_s: keep the pose
    REST = "rest"  # stalled ≥ rest_after_s: relax slowly to rest


class Watchdog:
    """Tracks the time since EMG last arrived and turns it into a state."""

    def __init__(self, cfg: WatchdogConfig) -> None:
        self._hold_ns = int(cfg.hold_after_s * 1e9)
        self._rest_ns = int(cfg.rest_after_s * 1e9)
        self._last_ns: int | None = None

    def feed(self, t_ns: int) -> None:
        """EMG arrived at host time `t_ns`."""
        self._last_ns = t_ns

    def stalled_ns(self, now_ns: int) -> int:
        return 0 if self._last_ns is None else now_ns - self._last_ns

    def state(self, now_ns: int) -> WatchdogState:
        if self._last_ns is None:
            return WatchdogState.WAITING
        stalled = now_ns - self._last_ns
        if stalled >= self._rest_ns:
            return WatchdogState.REST
        if stalled >= self._hold_ns:
            return WatchdogState.HOLD
        return WatchdogState.OK


def _per_joint(names: Sequence[str], default: float, overrides: dict[str, float]) -> np.ndarray:
    unknown = sorted(set(overrides) - set(names))
    if unknown:
        raise DexemgError(f"safety overrides name unknown joints: {', '.join(unknown)}")
    return np.array([overrides.get(n, default) for n in names], dtype=np.float64)


class MotionLimiter:
    """Moves a commanded pose toward a target within position, velocity and acceleration bounds.

    The velocity toward the target is capped so the joint can still stop at it with the
    acceleration bound (no overshoot; exact in discrete time), which is what makes holds and
    resumes smooth.
    All arrays are (J,) float64 in the robot's joint order; state is updated in place.
    """

    def __init__(
        self,
        lower_rad: np.ndarray,
        upper_rad: np.ndarray,
        max_velocity_rad_s: np.ndarray,
        max_acceleration_rad_s2: np.ndarray,
        q0_rad: np.ndarray,
    ) -> None:
        self.lower_rad = np.asarray(lower_rad, np.float64).copy()
        self.upper_rad = np.asarray(upper_rad, np.float64).copy()
        if np.any(self.lower_rad > self.upper_rad):
            raise DexemgError("joint limits: a lower limit is above its upper limit")
        self.v_max = np.asarray(max_velocity_rad_s, np.float64).copy()
        self.a_max = np.asarray(max_acceleration_rad_s2, np.float64).copy()
        self.q_rad = np.clip(np.asarray(q0_rad, np.float64), self.lower_rad, self.upper_rad)
        self.v_rad_s = np.zeros_like(self.q_rad)
        n = len(self.q_rad)
        self._e = np.empty(n)
        self._cap = np.empty(n)
        self._tmp = np.empty(n)
        self._v = np.empty(n)
        self._k = np.empty(n)
        self._adt2 = np.empty(n)

    def reset(self, q_rad: np.ndarray) -> None:
        np.clip(q_rad, self.lower_rad, self.upper_rad, out=self.q_rad)
        self.v_rad_s[:] = 0.0

    def step(self, target_rad: np.ndarray, dt_s: float,
             v_scale: np.ndarray | float = 1.0) -> np.ndarray:
        """Advance one tick toward `target_rad`; returns the new command (a view of the state).

        v_scale: factor (scalar or per joint) on the velocity bound, e.g. the slow rest speed.
        """
        e, cap, tmp, v, k = self._e, self._cap, self._tmp, self._v, self._k
        np.clip(target_rad, self.lower_rad, self.upper_rad, out=e)
        np.subtract(e, self.q_rad, out=e)
        # Braking cap: the largest speed from which decelerating by a_max·dt per tick stops
        # exactly at the target: k whole decrements plus the remainder r spread over k+1 ticks,
        # cap = a·dt·k + r / ((k+1)·dt) with k = ⌊√(1/4 + 2|e|/(a·dt²)) − 1/2⌋.
        adt2 = self._adt2
        np.multiply(self.a_max, dt_s * dt_s, out=adt2)
        np.abs(e, out=cap)
        np.divide(cap, adt2, out=k)
        k *= 2.0
        k += 0.25
        np.sqrt(k, out=k)
        k -= 0.5
        np.floor(k, out=k)
        np.add(k, 1.0, out=tmp)
        tmp *= k  # k(k+1)
        tmp *= 0.5
        tmp *= adt2
        np.subtract(cap, tmp, out=tmp)  # r = |e| − a·dt²·k(k+1)/2
        np.maximum(tmp, 0.0, out=tmp)
        np.multiply(self.a_max, dt_s, out=cap)
        cap *= k
        k += 1.0
        k *= dt_s
        np.divide(tmp, k, out=tmp)
        cap += tmp
        np.multiply(self.v_max, v_scale, out=tmp)
        np.minimum(cap, tmp, out=cap)
        # Desired velocity: reach the target this tick if allowed, else at the cap.
        np.divide(e, dt_s, out=v)
        np.clip(v, -cap, cap, out=v)
        # Acceleration bound relative to the previous velocity.
        np.multiply(self.a_max, dt_s, out=tmp)
        np.clip(v, self.v_rad_s - tmp, self.v_rad_s + tmp, out=v)
        # A velocity cap that just dropped (rest mode) wins over the acceleration bound.
        np.multiply(self.v_max, v_scale, out=tmp)
        np.clip(v, -tmp, tmp, out=v)
        np.multiply(v, dt_s, out=tmp)
        tmp += self.q_rad
        np.clip(tmp, self.lower_rad, self.upper_rad, out=tmp)
        # Velocity actually executed (differs from v only at a limit).
        np.subtract(tmp, self.q_rad, out=v)
        np.divide(v, dt_s, out=self.v_rad_s)
        self.q_rad[:] = tmp
        return self.q_rad

    def override(self, q_rad: np.ndarray, dt_s: float) -> None:
        """Replace the command after the fact (collision projection); velocity follows."""
        np.subtract(q_rad, self.q_rad, out=self._tmp)
        np.divide(self._tmp, dt_s, out=self.v_rad_s)
        self.q_rad[:] = q_rad


class Projector(Protocol):
    """`dexemg_cli.teleop.projector.SafetyProjector`'s interface.

    `project` returns a collision-free pose near the target and whether it differs; the
    counters say how often it had to keep the previous pose, and how often a QP failed.
    """

    fallbacks: int  # projections that could not clear the collision: q_prev returned
    qp_failures: int  # QP solves that reported no solution (never taken as a zero step)

    def project(self, q_target_rad: np.ndarray,
                q_prev_rad: np.ndarray) -> tuple[np.ndarray, bool]: ...


@dataclass
class SafetyCounters:
    """Counts of interventions since start, shown in the panel and logged."""

    clamped: int = 0  # ticks where the target lay outside the joint limits
    rate_limited: int = 0  # ticks where the velocity/acceleration bound changed the command
    collisions_rejected: int = 0  # ticks where the collision projection moved the command
    # ... of which the previous command was kept (not clearable, or too far in one tick)
    collision_fallbacks: int = 0
    collision_qp_failures: int = 0  # QP solves of the projection that found no solution
    emg_nonfinite: int = 0  # EMG values that arrived NaN/inf (given to the model as 0)
    emg_clipped: int = 0  # EMG values beyond the input limit (clipped to it)
    predictions_rejected: int = 0  # ticks whose model frames were non-finite / out of range
    nonfinite_blocked: int = 0  # safety stages whose non-finite output was undone (expect 0)
    wrist_rejected: int = 0  # wrist samples with NaN/inf or a zero quaternion (pose kept)


# The collision projection may move a joint at most this many velocity bounds' worth of travel
# from the previous command in one tick; a projection that needs more keeps the previous pose.
PROJECTION_STEP_FACTOR = 2.0


class SafetyLayer:
    """Watchdog + limits + motion bounds + collision projection, in the robot's joint order.

    The velocity/acceleration bounds hold on every tick the projection leaves alone and the
    tick after it. On a tick the projection moves the command (`last_collision_changed`) the
    step from the previous command is at most PROJECTION_STEP_FACTOR·v_max·dt per joint, so
    |q̇| ≤ 2·v_max; with the limiter capping the velocity again on the next tick, |Δq̇| per tick
    stays within 4·v_max on those two ticks.
    """

    def __init__(
        self,
        joint_names: Sequence[str],
        lower_rad: np.ndarray,
        upper_rad: np.ndarray,
        rest_rad: np.ndarray,
        safety: SafetyConfig,
        watchdog: WatchdogConfig,
        projector: Projector | None,
        couplings: Sequence[Coupling] = (),
    ) -> None:
        self.joint_names = tuple(joint_names)
        margin = safety.limit_margin_rad
        lower = np.asarray(lower_rad, np.float64) + margin
        upper = np.asarray(upper_rad, np.float64) - margin
        if np.any(lower > upper):
            raise DexemgError(f"safety.limit_margin_rad={margin} leaves no range on some joint")
        # mimic joints: every target is coupled before the motion bounds, and every command
        # after them (a mimic joint moves with its parent, never on its own)
        self._coupler = (Coupler(couplings, self.joint_names, lower, upper, "safety layer")
                         if couplings else None)
        self.rest_rad = self._couple(np.clip(np.asarray(rest_rad, np.float64), lower, upper))
        if projector is not None:  # the hand must be able to rest without touching itself
            self.rest_rad, _ = projector.project(self.rest_rad.copy(), self.rest_rad.copy())
            self.rest_rad = self._couple(np.clip(np.asarray(self.rest_rad, np.float64), lower,
                                                 upper))
        if not np.all(np.isfinite(self.rest_rad)):
            raise DexemgError("the rest pose is not finite; check the checkpoint's rest pose")
        v_max = _per_joint(self.joint_names, safety.max_velocity_rad_s,
                           safety.velocity_overrides_rad_s)
        a_max = _per_joint(self.joint_names, safety.max_acceleration_rad_s2,
                           safety.acceleration_overrides_rad_s2)
        self.limiter = MotionLimiter(lower, upper, v_max, a_max, self.rest_rad)
        self.watchdog = Watchdog(watchdog)
        self._rest_scale = np.minimum(1.0, watchdog.rest_velocity_rad_s / v_max)
        self._projector = projector
        self._hold_rad = self.rest_rad.copy()
        self._prev_rad = self.rest_rad.copy()
        self._target = np.empty_like(self.rest_rad)
        self._clipped = np.empty_like(self.rest_rad)
        self._scratch = np.empty_like(self.rest_rad)
        self._proposed = np.empty_like(self.rest_rad)
        self._step_cap = np.empty_like(self.rest_rad)
        self._step_fallbacks = 0
        self._state = WatchdogState.WAITING
        self.counters = SafetyCounters()
        self.last_collision_changed = False

    def _couple(self, q: np.ndarray) -> np.ndarray:
        return q if self._coupler is None else self._coupler.project(q)

    @property
    def command_rad(self) -> np.ndarray:
        return self.limiter.q_rad

    @property
    def checks_collisions(self) -> bool:
        """Whether commands are projected out of self-collision (a projector is attached)."""
        return self._projector is not None

    def step(self, model_target_rad: np.ndarray | None, now_ns: int, dt_s: float,
             rejected: bool = False) -> WatchdogState:
        """One tick: choose the target from the watchdog state, bound it, project it.

        model_target_rad: (J,) the model's newest pose in robot order, or None if none yet.
        rejected: the model's output this tick was refused; hold the pose as for a stall
        (a non-finite target counts as rejected too). Returns the watchdog state used; the
        command is `command_rad`.
        """
        if not (np.isfinite(dt_s) and dt_s > 0):
            raise DexemgError(f"safety layer: the tick period must be positive, got {dt_s}")
        state, scale = self._choose_target(model_target_rad, now_ns, rejected)
        q = self._bounded_step(dt_s, scale)
        self.last_collision_changed = False
        if self._projector is not None:
            self._project(self._projector, q, dt_s)
        return state

    def _choose_target(self, model_target_rad: np.ndarray | None, now_ns: int,
                       rejected: bool) -> tuple[WatchdogState, np.ndarray | float]:
        """The watchdog state of this tick and the target it sets (`_target`): the model's
        pose, the pose frozen at stall onset, the current command or the rest pose; and the
        speed scale (the slower return to rest)."""
        state = self.watchdog.state(now_ns)
        if model_target_rad is not None and not np.all(np.isfinite(model_target_rad)):
            self.counters.nonfinite_blocked += 1
            model_target_rad, rejected = None, True
        if rejected and state == WatchdogState.OK:
            state = WatchdogState.HOLD
        if state == WatchdogState.HOLD and self._state != WatchdogState.HOLD:
            self._hold_rad[:] = self.limiter.q_rad  # freeze the pose at stall onset
        self._state = state
        scale: np.ndarray | float = 1.0
        if state == WatchdogState.OK and model_target_rad is not None:
            self._target[:] = model_target_rad
        elif state == WatchdogState.HOLD:
            self._target[:] = self._hold_rad
        elif state == WatchdogState.OK:  # data arrived but the model has no frame yet
            self._target[:] = self.limiter.q_rad
        else:  # WAITING or REST
            self._target[:] = self.rest_rad
            scale = self._rest_scale
        return state, scale

    def _bounded_step(self, dt_s: float, scale: np.ndarray | float) -> np.ndarray:
        """The rate-limited step towards `_target` within the joint limits (couplings held,
        never a non-finite command), counting clamped and rate-limited ticks."""
        self._couple(self._target)
        lim = self.limiter
        clipped, scratch = self._clipped, self._scratch
        np.clip(self._target, lim.lower_rad, lim.upper_rad, out=clipped)
        np.subtract(self._target, clipped, out=scratch)
        np.abs(scratch, out=scratch)
        if scratch.max() > 0.0:
            self.counters.clamped += 1
        self._prev_rad[:] = lim.q_rad
        q = lim.step(self._target, dt_s, scale)
        if self._coupler is not None:  # per-joint bounds moved a mimic joint on its own
            self._coupler.project(q)
            np.subtract(q, self._prev_rad, out=lim.v_rad_s)
            lim.v_rad_s /= dt_s
        if not np.all(np.isfinite(q)):  # unreachable with finite targets; never send it
            self.counters.nonfinite_blocked += 1
            lim.reset(self._prev_rad)
            q = lim.q_rad
        np.subtract(q, clipped, out=scratch)
        np.abs(scratch, out=scratch)
        if scratch.max() > 1e-12:
            self.counters.rate_limited += 1
        return q

    def _project(self, projector: Projector, q: np.ndarray, dt_s: float) -> None:
        """Project the step `q` out of self-collision; a projected pose more than one tick's
        step cap away from the last command keeps that command instead."""
        lim, scratch = self.limiter, self._scratch
        self._proposed[:] = q
        q_safe, changed = projector.project(self._proposed, self._prev_rad)
        if changed and not np.all(np.isfinite(q_safe)):
            self.counters.nonfinite_blocked += 1
            q_safe = self._prev_rad  # collision-free: it was the last command
        if changed:
            np.clip(q_safe, lim.lower_rad, lim.upper_rad, out=self._proposed)
            self._couple(self._proposed)
            np.multiply(lim.v_max, PROJECTION_STEP_FACTOR * dt_s, out=self._step_cap)
            np.subtract(self._proposed, self._prev_rad, out=scratch)
            if np.any(np.abs(scratch) > self._step_cap):
                self._proposed[:] = self._prev_rad  # too far in one tick: keep the pose
                self._step_fallbacks += 1
            lim.override(self._proposed, dt_s)
            c = self.counters
            c.collision_fallbacks = projector.fallbacks + self._step_fallbacks
            c.collision_qp_failures = projector.qp_failures
            self.counters.collisions_rejected += 1
            self.last_collision_changed = True


@dataclass(frozen=True)
class ChannelQuality:
    """Signal checks for one EMG channel over the last window."""

    rms_uV: float
    flat: bool
    saturated: bool
    mains_fraction: float  # share of power at 50/60 Hz and their harmonics
    mains_overload: bool

    @property
    def ok(self) -> bool:
        return not (self.flat or self.saturated or self.mains_overload)


class SignalMonitor:
    """Keeps the last window of EMG per channel (ring buffer) and checks it on demand.

    `push` is cheap and runs every tick; `evaluate` (an FFT per channel) runs at panel rate.
    """

    def __init__(self, channels: int, rate_hz: float, cfg: SignalConfig) -> None:
        self._cfg = cfg
        self._rate_hz = rate_hz
        self._n = cfg.window_samples
        self._buf = np.zeros((self._n, channels), np.float32)
        self._pos = 0
        self._filled = 0

    def push(self, samples_uV: np.ndarray) -> None:
        """Append (k, C) samples."""
        k = len(samples_uV)
        if k >= self._n:
            self._buf[:] = samples_uV[-self._n:]
            self._pos = 0
        else:
            first = min(k, self._n - self._pos)
            self._buf[self._pos:self._pos + first] = samples_uV[:first]
            self._buf[:k - first] = samples_uV[first:]
            self._pos = (self._pos + k) % self._n
        self._filled = min(self._n, self._filled + k)

    @property
    def ready(self) -> bool:
        return self._filled >= self._n

    def evaluate(self) -> list[ChannelQuality]:
        """Per-channel quality over the last window (empty until a full window arrived)."""
        if not self.ready:
            return []
        cfg = self._cfg
        window = np.roll(self._buf, -self._pos, axis=0)  # oldest sample first
        q = emg_quality(window, self._rate_hz, cfg.full_scale_uV or None)
        rms, mains = q.rms_uV, q.mains_fraction
        live = rms >= cfg.flat_std_uV
        return [
            ChannelQuality(
                rms_uV=float(rms[c]),
                flat=not bool(live[c]),
                saturated=bool(q.saturation[c] >= cfg.saturation_fraction and live[c]),
                mains_fraction=float(mains[c]),
                mains_overload=bool(mains[c] >= cfg.mains_fraction and live[c]),
            )
            for c in range(len(rms))
        ]
