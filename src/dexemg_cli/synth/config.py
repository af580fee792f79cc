"""What a synthetic session is: who (user), when (session), what (protocol), how long.

Everything the operator does not choose (anatomy, armband placement, noise) is drawn from the
user and session numbers, so `SynthConfig(user=2, session=1)` is the same person on the same
day every time. A TOML file may set any field (`[synthetic]` table or top level).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

from annotated_types import Interval, MinLen

from dexemg_cli.errors import DexemgError
from dexemg_cli.toml_config import load, read_toml

Block = Literal["grasp", "objects", "rotate", "free", "rest"]
BLOCKS: tuple[str, ...] = get_args(Block)
# Default session start: 2026-01-01T09:00:00Z plus one day per session, so files of the same
# seed are identical to the byte and sessions of one user sort by date.
DEFAULT_START_NS = 1_767_258_000 * 1_000_000_000
DAY_NS = 86_400 * 1_000_000_000
Rate_hz = Annotated[float, Interval(ge=1.0, le=10_000.0)]
Seed = Annotated[int, Interval(ge=0, le=2**32 - 1)]
Physiology = Literal["v1", "v2"]
DEFAULT_PHYSIOLOGY: Physiology = "v2"


@dataclass(frozen=True)
class SynthConfig:
    """Parameters of one synthetic session; None means "drawn from user/session/seed".

    Each field's type and range is checked by `load_synth_config`; direct construction (code,
    not a file) checks only the rules between fields.
    """

    user: Annotated[int, Interval(ge=0, le=1_000_000)] = 0
    session: Annotated[int, Interval(ge=0, le=100_000)] = 0
    duration_s: Annotated[float, Interval(gt=0.0, le=86_400.0)] = 60.0
    protocol: Annotated[tuple[Block, ...], MinLen(1)] = ("grasp", "rotate", "free")
    # seed of everything random within the session; None → 1000 * user + session.
    seed: Seed | None = None
    # armband rotation from the reference placement (electrode 0 over the palmar midline);
    # None → drawn uniformly in 0–45° (one electrode pitch) per session.
    armband_rotation_deg: Annotated[float, Interval(ge=-360.0, le=360.0)] | None = None
    hand_side: Literal["right", "left"] = "right"
    emg_rate_hz: Annotated[float, Interval(ge=200.0, le=10_000.0)] = 500.0
    emg_channel_count: Annotated[int, Interval(ge=1, le=64)] = 8
    # samples per /emg/raw message (20 ms at 500 Hz, like a BLE armband packet train).
    emg_chunk_samples: Annotated[int, Interval(ge=1, le=1000)] = 10
    glove_rate_hz: Rate_hz = 90.0  # at most the EMG rate
    wrist_rate_hz: Rate_hz = 100.0  # at most the EMG rate
    mains_hz: Annotated[float, Interval(ge=50.0, le=60.0)] = field(
        default=50.0, metadata={"doc_expected": "50 or 60"})
    # electromechanical delay (EMG → force); None → drawn per user in 40–90 ms.
    electromechanical_delay_s: Annotated[float, Interval(ge=0.0, le=0.2)] | None = None
    # glove keypoint noise, RMS per point (m); None → drawn per session in 2–4 mm.
    keypoint_noise_m: Annotated[float, Interval(ge=0.0, le=0.05)] | None = None
    # probability that a glove frame is lost (frames are lost in short bursts).
    glove_drop_prob: Annotated[float, Interval(ge=0.0, lt=0.5)] = 0.005
    # session start on the host clock; None → DEFAULT_START_NS + session days.
    start_ns: Annotated[int, Interval(ge=0, le=2**63 - 1)] | None = None
    # seed of the synthetic population (anatomy of every user).
    population_seed: Seed = 0
    # EMG physiology: "v2" (the default) motor-unit pools, posture-dependent crosstalk,
    # grasp-specific co-activation, object-driven grip force, drifts, artefacts before the
    # high-pass; "v1" the earlier band-limited noise scaled by excitation, kept bit-identical
    # so every figure can be compared (docs/synthetic.md).
    physiology: Physiology = DEFAULT_PHYSIOLOGY

    def __post_init__(self) -> None:
        # accept "grasp,free" and lists as well as tuples
        if isinstance(self.protocol, str):
            object.__setattr__(self, "protocol",
                               tuple(p.strip() for p in self.protocol.split(",") if p.strip()))
        elif isinstance(self.protocol, list):
            object.__setattr__(self, "protocol", tuple(self.protocol))
        _validate(self)

    @property
    def effective_seed(self) -> int:
        """The seed actually used (stored in metadata)."""
        return 1000 * self.user + self.session if self.seed is None else self.seed

    @property
    def effective_start_ns(self) -> int:
        return DEFAULT_START_NS + self.session * DAY_NS if self.start_ns is None else self.start_ns

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["protocol"] = list(self.protocol)
        return d


def _validate(c: SynthConfig) -> None:
    """Rules between fields, and the choices code could get wrong without a file."""
    def bad(msg: str) -> None:
        raise DexemgError(f"invalid synthetic config: {msg}")

    if not c.protocol:
        bad("protocol must name at least one block")
    unknown = [b for b in c.protocol if b not in BLOCKS]
    if unknown:
        names = ", ".join(map(repr, unknown))
        bad(f"unknown protocol block(s) {names}; valid: {', '.join(BLOCKS)}")
    for name in ("glove_rate_hz", "wrist_rate_hz"):
        rate = getattr(c, name)
        if rate > c.emg_rate_hz:
            bad(f"{name} = {rate:g} must not exceed emg_rate_hz = {c.emg_rate_hz:g}")
    if c.mains_hz not in (50.0, 60.0):
        bad(f"mains_hz must be 50 or 60, got {c.mains_hz}")


def load_synth_config(path: str | Path | None = None, **overrides: Any) -> SynthConfig:
    """Read a TOML file (optional; a `[synthetic]` table or top-level keys) and apply keyword
    overrides (None values are ignored); the file and the overrides are validated."""
    data: dict[str, Any] = {}
    source = "command line"
    if path is not None:
        raw = read_toml(path, "synthetic config")
        where: tuple[str, ...] = ()
        data = raw
        if "synthetic" in raw:
            data, where = raw["synthetic"], ("synthetic",)
            outside = sorted(set(raw) - {"synthetic"})
            if outside or not isinstance(data, dict):
                raise DexemgError(f"synthetic config {path}: with a [synthetic] table, every key "
                                  f"goes inside it (outside: {', '.join(outside) or 'synthetic'})")
        load(SynthConfig, data, f"synthetic config {path}", where)
        source = f"synthetic config {path} with options"
    given = {k: v for k, v in overrides.items() if v is not None}
    if isinstance(given.get("protocol"), str):
        given["protocol"] = [p.strip() for p in given["protocol"].split(",") if p.strip()]
    return load(SynthConfig, {**data, **given}, source)
