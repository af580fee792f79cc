"""Teleoperation settings as frozen dataclasses, loaded from TOML and validated on load.

Every field has a documented default; `load_config(path)` reads a TOML file with the sections
`[loop]`, `[safety]`, `[watchdog]`, `[signal]` and `[wrist]` (all optional).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Literal

from dexemg_cli.errors import DexemgError
from dexemg_cli.toml_config import check_keys, read_toml

Mode = Literal["stream", "window"]


@dataclass(frozen=True)
class LoopConfig:
    """The fixed-rate control loop."""

    rate_hz: float = 50.0  # control ticks per second (one command per tick)
    # "stream": state carried, constant work per tick; "window": the published sliding window
    mode: Mode = "stream"
    # m in w_i = exp(-m·i) over past frames; 0 = off, larger m = less smoothing
    smoothing: float = 0.0
    threads: int = 0  # torch intra-op threads; 0 = chosen for the machine (see loop.choose_threads)
    stats_flush_s: float = 1.0  # how often buffered log records are written to the MCAP log


@dataclass(frozen=True)
class SafetyConfig:
    """Per-joint motion bounds applied to every command after the joint-limit clamp."""

    max_velocity_rad_s: float = 6.0  # |q̇| bound, every joint
    max_acceleration_rad_s2: float = 150.0  # |q̈| bound, every joint
    velocity_overrides_rad_s: dict[str, float] = field(default_factory=dict)  # joint → bound
    acceleration_overrides_rad_s2: dict[str, float] = field(default_factory=dict)
    collision_check: bool = True  # project each command through the self-collision QP
    limit_margin_rad: float = 0.0  # keep this far inside the URDF limits
    # A model frame this far outside any joint limit (or non-finite) is rejected: pose held.
    prediction_tolerance_rad: float = 0.5


@dataclass(frozen=True)
class WatchdogConfig:
    """What happens when EMG stops arriving."""

    hold_after_s: float = 0.1  # EMG stalled this long → hold the pose
    rest_after_s: float = 1.0  # stalled this long → move slowly to the rest pose
    rest_velocity_rad_s: float = 0.5  # joint speed while relaxing to rest


@dataclass(frozen=True)
class SignalConfig:
    """Per-channel signal checks shown in the panel (warnings, never stops)."""

    window_samples: int = 256  # samples per channel the checks look at (~0.5 s at 500 Hz)
    flat_std_uV: float = 0.5  # below this standard deviation a channel counts as flat (lead off)
    full_scale_uV: float = 0.0  # ADC full scale; 0 = detect clipping as a plateau at the peak
    # EMG beyond ±full_scale_uV (or ±this when full scale is 0) is clipped before the model;
    # 0.2 V is beyond the input range of any EMG front end.
    max_input_uV: float = 200_000.0
    saturation_fraction: float = 0.02  # this share of samples at full scale → saturated
    mains_fraction: float = 0.5  # this share of power at 50/60 Hz and harmonics → mains overload


@dataclass(frozen=True)
class WristConfig:
    """Tracker pose → robot hand base pose."""

    tracker_to_hand_xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # hand origin in tracker
    tracker_to_hand_xyzw: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    home_xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.3)  # hand base at calibration, world
    home_xyzw: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class TeleopConfig:
    loop: LoopConfig = field(default_factory=LoopConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)
    signal: SignalConfig = field(default_factory=SignalConfig)
    wrist: WristConfig = field(default_factory=WristConfig)

    def __post_init__(self) -> None:
        validate(self)


def _positive(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise DexemgError(f"teleop config: {name} must be a positive number, got {value!r}")


def validate(cfg: TeleopConfig) -> None:
    """Reject settings that would make the loop unsafe or meaningless."""
    _positive("loop.rate_hz", cfg.loop.rate_hz)
    if cfg.loop.mode not in ("stream", "window"):
        raise DexemgError(
            f"teleop config: loop.mode must be stream or window, got {cfg.loop.mode!r}")
    if cfg.loop.smoothing < 0:
        raise DexemgError("teleop config: loop.smoothing must be ≥ 0")
    if cfg.loop.threads < 0:
        raise DexemgError("teleop config: loop.threads must be ≥ 0")
    _positive("loop.stats_flush_s", cfg.loop.stats_flush_s)
    _positive("safety.max_velocity_rad_s", cfg.safety.max_velocity_rad_s)
    _positive("safety.max_acceleration_rad_s2", cfg.safety.max_acceleration_rad_s2)
    for name, table in (("velocity", cfg.safety.velocity_overrides_rad_s),
                        ("acceleration", cfg.safety.acceleration_overrides_rad_s2)):
        for joint, value in table.items():
            _positive(f"safety.{name}_overrides.{joint}", value)
    if cfg.safety.limit_margin_rad < 0:
        raise DexemgError("teleop config: safety.limit_margin_rad must be ≥ 0")
    _positive("safety.prediction_tolerance_rad", cfg.safety.prediction_tolerance_rad)
    _positive("signal.max_input_uV", cfg.signal.max_input_uV)
    if not (math.isfinite(cfg.signal.full_scale_uV) and cfg.signal.full_scale_uV >= 0):
        raise DexemgError("teleop config: signal.full_scale_uV must be ≥ 0 (0 = unknown)")
    _positive("watchdog.hold_after_s", cfg.watchdog.hold_after_s)
    _positive("watchdog.rest_after_s", cfg.watchdog.rest_after_s)
    _positive("watchdog.rest_velocity_rad_s", cfg.watchdog.rest_velocity_rad_s)
    if cfg.watchdog.rest_after_s <= cfg.watchdog.hold_after_s:
        raise DexemgError("teleop config: watchdog.rest_after_s must exceed hold_after_s")
    if cfg.signal.window_samples < 32:
        raise DexemgError("teleop config: signal.window_samples must be ≥ 32")
    if len(cfg.wrist.tracker_to_hand_xyz_m) != 3 or len(cfg.wrist.home_xyz_m) != 3:
        raise DexemgError("teleop config: wrist positions need 3 values (x, y, z) in metres")
    for name in ("tracker_to_hand_xyzw", "home_xyzw"):
        q = getattr(cfg.wrist, name)
        if len(q) != 4 or abs(math.sqrt(sum(v * v for v in q)) - 1.0) > 1e-3:
            raise DexemgError(f"teleop config: wrist.{name} must be a unit quaternion x, y, z, w")


_SECTIONS = {"loop": LoopConfig, "safety": SafetyConfig, "watchdog": WatchdogConfig,
             "signal": SignalConfig, "wrist": WristConfig}


def _section(cls: type, name: str, table: dict[str, Any]) -> Any:
    check_keys(table, (f.name for f in fields(cls)), f"teleop config [{name}]")
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in table.items()}
    return cls(**values)


def load_config(path: str | Path | None = None, **overrides: Any) -> TeleopConfig:
    """Defaults, then the TOML file (if any), then `overrides` given as section__field=value."""
    sections: dict[str, Any] = {}
    if path is not None:
        data = read_toml(path, "teleop config")
        unknown = sorted(set(data) - set(_SECTIONS))
        if unknown:
            raise DexemgError(f"teleop config {path}: unknown section(s) {', '.join(unknown)}")
        sections = {name: _section(_SECTIONS[name], name, data[name]) for name in data}
    cfg = TeleopConfig(**sections)
    for key, value in overrides.items():
        if value is None:
            continue
        section, _, name = key.partition("__")
        cfg = replace(cfg, **{section: replace(getattr(cfg, section), **{name: value})})
    return cfg
