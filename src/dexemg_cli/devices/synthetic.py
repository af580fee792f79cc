"""`synthetic` — the synthetic operator as a live source, paced by a clock.

For `teleop --emg synthetic` (and `record --emg synthetic`) without hardware: samples become
available as the clock passes their times, in 20 ms packets like a BLE armband's, stamped on
the clock. With the system clock that is real time; with a simulated clock it runs exactly as
fast as the consumer advances time. Options in the spec: `synthetic:user=2,session=1,seed=5`
(also `armband_rotation_deg`); the same user/session/seed give the same operator as
`dexemg record --source synthetic`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dexemg_cli.devices.base import Chunk, ClockOffset, StreamKind
from dexemg_cli.errors import DexemgError

CHUNK_S = 0.02
MAX_CATCH_UP_S = 2.0  # a consumer that paused longer skips ahead instead of flooding
_INT_KEYS = ("user", "session", "seed")
_FLOAT_KEYS = ("armband_rotation_deg",)


def parse_synthetic_argument(argument: str) -> dict[str, Any]:
    """`user=2,session=1,seed=5` → SynthConfig overrides; unknown keys are a clear error."""
    out: dict[str, Any] = {}
    for pair in filter(None, (p.strip() for p in argument.split(","))):
        key, sep, value = pair.partition("=")
        key = key.strip()
        if not sep or key not in _INT_KEYS + _FLOAT_KEYS:
            raise DexemgError(
                f"bad synthetic option {pair!r}; use synthetic:KEY=VALUE with keys "
                f"{', '.join(_INT_KEYS + _FLOAT_KEYS)}"
            )
        try:
            out[key] = int(value) if key in _INT_KEYS else float(value)
        except ValueError as exc:
            raise DexemgError(f"synthetic option {key} needs a number, got {value!r}") from exc
    return out


@dataclass
class SyntheticSource:
    """One stream (`emg`, `keypoints` or `wrist`) of a `SyntheticStream`, paced by `clock`."""

    kind: StreamKind
    config: Any  # SynthConfig
    clock: Any = None  # teleop Clock; default the system clock
    name: str = "synthetic"
    motion: Any = None  # an intent to follow instead of the protocol (the sim's operator)
    _stream: Any = None
    _generated_ns: int = 0
    _seq: int = 0
    _info: dict = field(default_factory=dict)

    def start(self) -> None:
        """Begin the operator at the clock's now."""
        from dexemg_cli.synth import SyntheticStream

        if self.clock is None:
            from dexemg_cli.clock import SystemClock

            self.clock = SystemClock()
        start_ns = int(self.clock.now_ns())
        self._stream = SyntheticStream(self.config, start_ns=start_ns, motion=self.motion)
        self._generated_ns = start_ns
        self._info = {"driver": "synthetic", "synthetic": self._stream.metadata.get("synthetic"),
                      "sample_rate_hz": self.config.emg_rate_hz,
                      "channel_count": self.config.emg_channel_count}

    @property
    def engine(self) -> Any:
        """The running `SynthEngine` (its user, donning and physiology); None before start."""
        return None if self._stream is None else self._stream.engine

    @property
    def delay_s(self) -> float:
        """The operator's electromechanical delay: EMG leads the motion it causes by this."""
        return 0.0 if self._stream is None else self._stream.engine.delay_s

    @property
    def rate_hz(self) -> float:
        return {"emg": self.config.emg_rate_hz, "keypoints": self.config.glove_rate_hz,
                "wrist": self.config.wrist_rate_hz}[self.kind]

    @property
    def skeleton_name(self) -> str:
        return "manus-25" if self.kind == "keypoints" else ""

    @property
    def full_scale_uV(self) -> float | None:
        """The simulated ADC's clipping level (µV) for EMG."""
        from dexemg_cli.synth.surface_emg import ADC_FULL_SCALE_UV

        return ADC_FULL_SCALE_UV if self.kind == "emg" else None

    @property
    def dropped_samples(self) -> int:
        return 0  # packets skipped after a long pause show as a jump in `Chunk.seq`

    @property
    def offsets(self) -> tuple[ClockOffset, ...]:
        return ()  # generated on the host clock

    @property
    def exhausted(self) -> bool:
        return False

    def info(self) -> dict:
        return dict(self._info)

    def read(self, timeout_s: float) -> list[Chunk]:
        """20 ms packets the clock has passed; waits up to `timeout_s` for the next one."""
        if self._stream is None:
            raise DexemgError(f"{self.name}: read() before start()")
        chunk_ns = int(CHUNK_S * 1e9)
        now = int(self.clock.now_ns())
        if now < self._generated_ns + chunk_ns and timeout_s > 0:
            wait_until = min(self._generated_ns + chunk_ns, now + int(timeout_s * 1e9))
            self.clock.sleep_until_ns(wait_until)
            now = int(self.clock.now_ns())
        packets = (now - self._generated_ns) // chunk_ns
        if packets <= 0:
            return []
        max_packets = int(MAX_CATCH_UP_S / CHUNK_S)
        if packets > max_packets:  # skip what nobody read; the seq jump marks the loss
            skipped = packets - max_packets
            self._stream.read(skipped * CHUNK_S)
            self._generated_ns += skipped * chunk_ns
            self._seq += skipped
            packets = max_packets
        block = self._stream.read(packets * CHUNK_S)
        start_ns = self._generated_ns
        self._generated_ns += packets * chunk_ns
        return self._chunks(block, start_ns, packets, chunk_ns)

    def _chunks(self, block: dict, start_ns: int, packets: int, chunk_ns: int) -> list[Chunk]:
        """Cut one generated block into per-packet chunks of this source's kind."""
        if self.kind == "emg":
            t_ns, values, valid = block["emg_t_ns"], block["emg_uV"], None
        elif self.kind == "keypoints":
            t_ns, values, valid = (block["keypoints_t_ns"], block["keypoints_m"],
                                   block["keypoints_valid"])
        else:
            t_ns = block["wrist_t_ns"]
            values = np.concatenate([block["wrist_position_m"],
                                     block["wrist_orientation_xyzw"]], axis=1)
            valid = None
        t_ns = np.asarray(t_ns, np.int64)
        bins = np.clip((t_ns - start_ns) // chunk_ns, 0, packets - 1)
        out = []
        for p in range(packets):
            idx = np.flatnonzero(bins == p)
            if len(idx):
                out.append(Chunk(self.kind, t_ns[idx], values[idx], self.rate_hz, self._seq,
                                 None if valid is None else valid[idx]))
                self._seq += 1
        return out

    def stop(self) -> None:
        self._stream = None


def open_synthetic(argument: str, kind: StreamKind, **options: object) -> SyntheticSource:
    """Registry entry for `synthetic[:user=U,session=S,seed=N]`; option clock (teleop)."""
    from dexemg_cli.synth import load_synth_config

    clock = options.pop("clock", None)
    unknown = set(options) - {"config"}
    if unknown:
        raise DexemgError(f"unknown synthetic source options {sorted(unknown)}")
    config = options.get("config") or load_synth_config(
        None, duration_s=3600.0, **parse_synthetic_argument(argument)
    )
    return SyntheticSource(kind, config, clock=clock, name=f"synthetic:{argument}".rstrip(":"))
