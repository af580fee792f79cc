"""Teleoperation settings as frozen dataclasses, loaded from TOML and validated on load.

Every field has a documented default and allowed range; `load_config(path)` reads a TOML file
with the sections `[loop]`, `[safety]`, `[watchdog]`, `[signal]`, `[wrist]`, `[effort]` and
`[latch]` (all optional).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

from annotated_types import Interval

from dexemg_cli.errors import DexemgError
from dexemg_cli.toml_config import load, read_toml

Mode = Literal["stream", "window"]
WrapCloses = Literal["distal", "all"]
Position_m = Annotated[float, Interval(ge=-10.0, le=10.0)]
QuatComponent = Annotated[float, Interval(ge=-1.0, le=1.0)]
Velocity_rad_s = Annotated[float, Interval(gt=0.0, le=1e6)]
Acceleration_rad_s2 = Annotated[float, Interval(gt=0.0, le=1e9)]


@dataclass(frozen=True)
class LoopConfig:
    """The fixed-rate control loop."""

    rate_hz: Annotated[float, Interval(ge=1.0, le=1000.0)] = 50.0  # ticks (commands) per second
    # "stream": state carried, constant work per tick; "window": the published sliding window
    mode: Mode = "stream"
    # m in w_i = exp(-m·i) over past frames; 0 = off, larger m = less smoothing
    smoothing: Annotated[float, Interval(ge=0.0, le=100.0)] = 0.0
    # torch intra-op threads; 0 = chosen for the machine (see loop.choose_threads)
    threads: Annotated[int, Interval(ge=0, le=256)] = 0
    # how often buffered log records are written to the MCAP log
    stats_flush_s: Annotated[float, Interval(gt=0.0, le=60.0)] = 1.0


@dataclass(frozen=True)
class SafetyConfig:
    """Per-joint motion bounds applied to every command after the joint-limit clamp."""

    max_velocity_rad_s: Velocity_rad_s = 6.0  # |q̇| bound, every joint
    max_acceleration_rad_s2: Acceleration_rad_s2 = 150.0  # |q̈| bound, every joint
    # joint name → its own bound, replacing the one above for that joint
    velocity_overrides_rad_s: dict[str, Velocity_rad_s] = field(default_factory=dict)
    acceleration_overrides_rad_s2: dict[str, Acceleration_rad_s2] = field(default_factory=dict)
    collision_check: bool = True  # project each command through the self-collision QP
    # keep this far inside the URDF limits
    limit_margin_rad: Annotated[float, Interval(ge=0.0, le=0.5)] = 0.0
    # a model frame this far outside any joint limit (or non-finite) is rejected: pose held
    prediction_tolerance_rad: Annotated[float, Interval(gt=0.0, le=3.2)] = 0.5


@dataclass(frozen=True)
class WatchdogConfig:
    """What happens when EMG stops arriving."""

    hold_after_s: Annotated[float, Interval(gt=0.0, le=60.0)] = 0.1  # stalled this long → hold
    # stalled this long → move slowly to the rest pose (must exceed hold_after_s)
    rest_after_s: Annotated[float, Interval(gt=0.0, le=600.0)] = 1.0
    # joint speed while relaxing to rest
    rest_velocity_rad_s: Annotated[float, Interval(gt=0.0, le=10.0)] = 0.5


@dataclass(frozen=True)
class SignalConfig:
    """Per-channel signal checks shown in the panel (warnings, never stops)."""

    # samples per channel the checks look at (~0.5 s at 500 Hz)
    window_samples: Annotated[int, Interval(ge=32, le=65_536)] = 256
    # below this standard deviation a channel counts as flat (lead off)
    flat_std_uV: Annotated[float, Interval(ge=0.0, le=1e4)] = 0.5
    # ADC full scale; 0 = detect clipping as a plateau at the peak
    full_scale_uV: Annotated[float, Interval(ge=0.0, le=1e7)] = 0.0
    # EMG beyond ±full_scale_uV (±this when the full scale is 0) is clipped before the model;
    # 0.2 V is beyond the input range of any EMG front end
    max_input_uV: Annotated[float, Interval(gt=0.0, le=3.4028234663852886e38)] = 200_000.0
    # this share of samples at full scale → saturated
    saturation_fraction: Annotated[float, Interval(ge=0.0, le=1.0)] = 0.02
    # this share of power at 50/60 Hz and harmonics → mains overload
    mains_fraction: Annotated[float, Interval(ge=0.0, le=1.0)] = 0.5


@dataclass(frozen=True)
class WristConfig:
    """Tracker pose → robot hand base pose (positions in metres, quaternions x, y, z, w)."""

    # hand origin in the tracker frame
    tracker_to_hand_xyz_m: tuple[Position_m, Position_m, Position_m] = (0.0, 0.0, 0.0)
    tracker_to_hand_xyzw: tuple[QuatComponent, QuatComponent, QuatComponent, QuatComponent] = (
        0.0, 0.0, 0.0, 1.0)
    # hand base at calibration, world frame
    home_xyz_m: tuple[Position_m, Position_m, Position_m] = (0.0, 0.0, 0.3)
    home_xyzw: tuple[QuatComponent, QuatComponent, QuatComponent, QuatComponent] = (
        0.0, 0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        for name in ("tracker_to_hand_xyzw", "home_xyzw"):
            q = getattr(self, name)
            if abs(math.sqrt(sum(v * v for v in q)) - 1.0) > 1e-3:
                raise DexemgError(f"wrist.{name} = {list(q)} must be a unit "
                                  "quaternion x, y, z, w")


@dataclass(frozen=True)
class EffortConfig:
    """Decoded grip effort → closure beyond the decoded pose (`teleop.effort`), before the
    safety layer. Only a model with an effort output has anything to map."""

    # on when the model has an effort output; false: the effort is logged and sent, never
    # mapped onto the command
    enabled: bool = True
    # closure added per flexion joint of a finger in contact per unit of effort above the
    # baseline. Everyday grasps take a few per cent of the maximal grip (the shipped model's
    # decoded holds in the simulator's EMG loop: mean 0.037, at most 0.07), so 1 rad per unit
    # maps a hold onto a few hundredths of a radian and a squeeze (grip force ×1.5–3) onto
    # 0.05–0.15 rad
    gain_rad: Annotated[float, Interval(ge=0.0, le=3.0)] = 1.0
    # effort below this adds nothing (the decoded effort of a relaxed, open hand)
    baseline: Annotated[float, Interval(ge=0.0, lt=1.0)] = 0.02
    # the closure never exceeds this: the over-command at which the simulated hand's servos
    # reach full torque (`hands.mjcf.SERVO_FULL_EFFORT_ERROR_RAD`); more only pushes harder on
    # the joint limits and the projector
    max_closure_rad: Annotated[float, Interval(ge=0.0, le=0.5)] = 0.15
    # a finger whose flexion joints sit this far from straight toward their limits (mean,
    # 0 straight … 1 at the limits) is in contact; the thumb when any other finger is
    contact_closure: Annotated[float, Interval(gt=0.0, le=1.0)] = 0.2
    # with at most this many fingers in contact the grasp is a pinch and the thumb closes at
    # every flexion joint; with more (power, spherical) only at its distal joint
    pinch_fingers: Annotated[int, Interval(ge=0, le=4)] = 2
    # which joints close in a wrap (more fingers in contact than a pinch: power, spherical,
    # the retargeter's wrapped grasps): "distal", each digit's last flexion joint (DIP, the
    # thumb's IP), pressing the object into the palm; "all", every flexion joint of the
    # fingers and the thumb's distal one. Proximal closure levers a wrapped object out of the
    # hand: with "all", the retrained sample model's unseen cylinders fell from 2/6 placed to
    # 0/6 (benchmarks/sim/sim_effort_cause.py, docs/teleop.md "Grip effort")
    wrap_closes: WrapCloses = "distal"
    # time constant of the exponential smoothing of the decoded effort; 0 = none
    smoothing_s: Annotated[float, Interval(ge=0.0, le=5.0)] = 0.1
    # the grip-torque bound (`teleop.effort`, "The torque bound"): each flexion joint's command
    # leads the robot's measured angle by at most the share of `full_torque_lead_rad` the
    # decoded effort asks for, so a position servo presses with at most that share of its
    # torque. Needs an output that reports measured joints (the simulator); off by default
    torque_bound: bool = False
    # the share of the servo torque a relaxed effort still gets (a light object is held)
    torque_floor: Annotated[float, Interval(ge=0.0, le=1.0)] = 0.2
    # the decoded effort at which the bound reaches the servo's full torque
    full_torque_effort: Annotated[float, Interval(gt=0.0, le=1.0)] = 1.0
    # the command-to-measured lead at which the servos reach full torque (the simulated
    # hand's: `hands.mjcf.SERVO_FULL_EFFORT_ERROR_RAD`)
    full_torque_lead_rad: Annotated[float, Interval(gt=0.0, le=1.0)] = 0.15
    # lead allowed on top of the bound per rad/s of measured closing speed, for the servo's
    # own damping (the bound holds the torque that presses, not the one that moves the
    # finger): under the bound alone a free finger would crawl (wave22's PIP at the floor's
    # 0.03 rad lead: 0.8 rad/s, its DIP 0.46 rad/s, i.e. 0.04 and 0.065 s of lead per rad/s).
    # Below both, as the measured speed of a finger pressing on an object is contact noise
    # that more lead turns into grip (benchmarks/teleop/torque_bound.py)
    damping_lead_s: Annotated[float, Interval(ge=0.0, le=1.0)] = 0.03


@dataclass(frozen=True)
class LatchConfig:
    """The grasp latch (`teleop.latch`): after a sustained decoded closure, the closed fingers'
    flexion joints do not open until a sustained decoded opening. Decoded signal only; before
    the safety layer. The defaults are measured on the sample model's decoded holds against its
    free motion (docs/teleop.md "Grasp latch")."""

    enabled: bool = False  # off by default (`teleop --latch`, `sim bench --loop --latch`)
    # a finger is closed when the mean decoded angle of its flexion joints exceeds this
    # (free motion stays below 0.22 rad in 99 % of ticks; holds above 0.43 in 95 %)
    engage_flexion_rad: Annotated[float, Interval(ge=0.0, le=3.2)] = 0.4
    # finger → its own engage threshold (the thumb's flexion joints move less: free motion
    # below 0.11 rad in 99 % of ticks, holds above 0.24 rad in 95 %)
    engage_overrides_rad: dict[str, Annotated[float, Interval(ge=0.0, le=3.2)]] = field(
        default_factory=lambda: {"thumb": 0.2})
    # ... for this long without a break (a brief spike never engages)
    engage_s: Annotated[float, Interval(gt=0.0, le=10.0)] = 0.3
    # released when the decoded flexion falls this far below the latched value ...
    release_margin_rad: Annotated[float, Interval(gt=0.0, le=3.2)] = 0.3
    # ... for this long without a break
    release_s: Annotated[float, Interval(gt=0.0, le=10.0)] = 0.3


@dataclass(frozen=True)
class TeleopConfig:
    """The whole teleop configuration, one field per TOML table."""

    loop: LoopConfig = field(default_factory=LoopConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)
    signal: SignalConfig = field(default_factory=SignalConfig)
    wrist: WristConfig = field(default_factory=WristConfig)
    effort: EffortConfig = field(default_factory=EffortConfig)
    latch: LatchConfig = field(default_factory=LatchConfig)

    def __post_init__(self) -> None:
        if self.watchdog.rest_after_s <= self.watchdog.hold_after_s:
            raise DexemgError(
                f"watchdog.rest_after_s = {self.watchdog.rest_after_s:g} must exceed "
                f"hold_after_s = {self.watchdog.hold_after_s:g}")


def load_config(path: str | Path | None = None, **overrides: Any) -> TeleopConfig:
    """Defaults, then the TOML file (if any), then `overrides` given as section__field=value
    (None = not given); both the file and the overrides are validated."""
    cfg = TeleopConfig()
    if path is not None:
        cfg = load(TeleopConfig, read_toml(path, "teleop config"), f"teleop config {path}")
    given = {k: v for k, v in overrides.items() if v is not None}
    if not given:
        return cfg
    table = dataclasses.asdict(cfg)
    for key, value in given.items():
        section, _, name = key.partition("__")
        table[section][name] = value
    return load(TeleopConfig, table, "command line")
