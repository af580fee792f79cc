"""Lab Streaming Layer inlets as sources: EMG, glove keypoints and wrist poses from any LSL outlet.

LSL stamps samples on the sender's clock; nothing is synchronised unless the receiver applies
`time_correction()`. The source re-measures that offset every few seconds (clocks drift by tens
of ppm), maps every sample to the host UNIX clock and keeps the offset history so the recorder
can store it with the session.

Channel conventions: EMG in µV unless the stream's channel metadata says otherwise; MoCap
streams carry `PositionX/Y/Z` (m), `OrientationA–D` (quaternion a + bi + cj + dk, i.e. w, x, y,
z) and optionally `Confidence`; glove streams carry K × 3 positions (optionally K × 4 with a
per-node confidence), K = 25 (manus-25) or 21 (mediapipe-21).
"""

from __future__ import annotations

import logging
import re
import time
from dataclasses import dataclass, field

import numpy as np

from dexemg_cli.devices.base import Chunk, ClockOffset, StreamKind
from dexemg_cli.errors import DexemgError

log = logging.getLogger(__name__)

# Keys a query may name; each is a field of the LSL stream description.
QUERY_KEYS = ("name", "type", "source_id", "hostname", "channel_count", "nominal_srate")

# Channel unit strings (lower case) → factor to the unit the session stores.
_VOLT_FACTORS_TO_UV = {
    "uv": 1.0, "µv": 1.0, "microvolts": 1.0, "microvolt": 1.0,
    "mv": 1e3, "millivolts": 1e3, "millivolt": 1e3,
    "v": 1e6, "volts": 1e6, "volt": 1e6,
}
_LENGTH_FACTORS_TO_M = {
    "m": 1.0, "meters": 1.0, "metres": 1.0, "meter": 1.0,
    "cm": 1e-2, "centimeters": 1e-2, "mm": 1e-3, "millimeters": 1e-3, "millimetres": 1e-3,
}
_SKELETON_BY_NODES = {25: "manus-25", 21: "mediapipe-21"}
# The MoCap channel order this package writes and, for unlabelled 7/8-channel streams, reads.
MOCAP_CHANNELS = ("PositionX", "PositionY", "PositionZ",
                  "OrientationA", "OrientationB", "OrientationC", "OrientationD")
_FORMATS = {1: "float32", 2: "double64", 3: "string", 4: "int32", 5: "int16", 6: "int8",
            7: "int64"}
GAP_S = 0.2  # a stamp gap longer than this is lost data, not sender jitter


def parse_query(query: str) -> str:
    """`type=EMG,name=Myo` → the LSL XPath predicate `type='EMG' and name='Myo'`.

    Pairs are separated by `,` or `&`; keys are limited to the stream-description fields so a
    typo fails here with a clear message instead of silently matching nothing.
    """
    query = query.strip()
    if not query:
        raise DexemgError(
            "empty LSL query; write it as lsl:KEY=VALUE, e.g. lsl:type=EMG or lsl:name=Manus"
        )
    clauses = []
    for pair in re.split(r"[,&]", query):
        key, sep, value = pair.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not key or not value:
            raise DexemgError(
                f"bad LSL query {query!r}; write it as KEY=VALUE pairs, e.g. type=EMG,name=Myo"
            )
        if key not in QUERY_KEYS:
            raise DexemgError(
                f"unknown LSL query key {key!r} in {query!r}; use one of {', '.join(QUERY_KEYS)}"
            )
        if "'" in value:
            raise DexemgError(f"LSL query values cannot contain quotes: {value!r}")
        clauses.append(f"{key}='{value}'")
    return " and ".join(clauses)


def pose_to_mocap(position_m: np.ndarray, quat_xyzw: np.ndarray) -> np.ndarray:
    """Position (..., 3) m and quaternion (..., 4) x, y, z, w → MoCap channels (..., 7).

    The one place the LSL quaternion convention is written: OrientationA–D hold the
    quaternion a + bi + cj + dk, so A is the scalar part w and B, C, D are x, y, z.
    """
    q = np.asarray(quat_xyzw, np.float64)
    return np.concatenate([np.asarray(position_m, np.float64), q[..., 3:4], q[..., :3]], axis=-1)


def mocap_to_pose(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """MoCap channels (..., 7) in `MOCAP_CHANNELS` order → (position (..., 3) m, quaternion
    (..., 4) x, y, z, w, as this package stores it); the inverse of `pose_to_mocap`."""
    v = np.asarray(values, np.float64)
    return v[..., :3].copy(), np.concatenate([v[..., 4:7], v[..., 3:4]], axis=-1)


@dataclass(frozen=True)
class ChannelInfo:
    """Per-channel description read from the stream's `desc/channels` metadata (may be empty)."""

    label: str
    type: str
    unit: str


@dataclass
class _Layout:
    """How the stream's channels map onto the chunk values of one kind."""

    scale: float  # unit factor applied to every selected channel
    columns: np.ndarray  # (n_values,) channel index per output value (wrist: MOCAP_CHANNELS order)
    confidence: np.ndarray | None = None  # keypoints/wrist: channel index of per-node confidence
    skeleton: str = ""
    nodes: int = 0


def _channels(info: object, count: int) -> list[ChannelInfo]:
    """Read channel labels/types/units from an LSL StreamInfo; missing entries are blank."""
    out: list[ChannelInfo] = []
    ch = info.desc().child("channels").child("channel")  # type: ignore[attr-defined]
    while not ch.empty() and len(out) < count:
        out.append(
            ChannelInfo(
                ch.child_value("label"), ch.child_value("type"), ch.child_value("unit")
            )
        )
        ch = ch.next_sibling()
    if len(out) < count:
        out += [ChannelInfo("", "", "")] * (count - len(out))
    return out


def _unit_factor(units: list[str], table: dict[str, float], default: float, what: str) -> float:
    """One scale factor for all channels; mixed or unknown units are a clear error."""
    named = {u.strip().lower() for u in units if u.strip()}
    if not named:
        return default
    if len(named) > 1:
        raise DexemgError(f"LSL {what} stream mixes channel units {sorted(named)}; use one unit")
    unit = named.pop()
    if unit not in table:
        raise DexemgError(
            f"LSL {what} stream has unit {unit!r}; supported: {', '.join(sorted(table))}"
        )
    return table[unit]


def plan_layout(kind: StreamKind, channels: list[ChannelInfo], skeleton: str = "") -> _Layout:
    """Decide how to read the stream's channels for `kind`, or say why the stream does not fit."""
    if kind == "emg":
        factor = _unit_factor([c.unit for c in channels], _VOLT_FACTORS_TO_UV, 1.0, "EMG")
        return _Layout(scale=factor, columns=np.arange(len(channels)))
    if kind == "wrist":
        return _wrist_layout(channels)
    return _keypoint_layout(channels, skeleton)


def _wrist_layout(channels: list[ChannelInfo]) -> _Layout:
    """Position and orientation columns by their labels (PositionX… OrientationD), else the
    first 7 of 7 or 8 unlabelled channels; an optional confidence column."""
    n = len(channels)
    types = [c.type.strip().lower() for c in channels]
    labels = [c.label.strip().lower() for c in channels]
    names = [c.lower() for c in MOCAP_CHANNELS]
    keys = [t or lab for t, lab in zip(types, labels, strict=True)]
    if all(name in keys for name in names):
        cols = np.array([keys.index(name) for name in names])
    elif n in (7, 8):  # unlabelled: X Y Z A B C D [Confidence]
        cols = np.arange(7)
    else:
        raise DexemgError(
            f"LSL wrist stream has {n} channels without PositionX/Y/Z and OrientationA–D "
            "labels; send 7 channels (x, y, z, qw, qx, qy, qz) or label them"
        )
    conf = [i for i, k in enumerate(keys) if k == "confidence"]
    if not conf and n == 8:
        conf = [7]
    pos_units = [channels[i].unit for i in cols[:3]]
    factor = _unit_factor(pos_units, _LENGTH_FACTORS_TO_M, 1.0, "wrist")
    return _Layout(factor, cols, np.array(conf[:1]) if conf else None)


def _keypoint_layout(channels: list[ChannelInfo], skeleton: str) -> _Layout:
    """Glove keypoints: x, y, z per node, with a Confidence channel per node where the stream
    types one (or every fourth channel); the skeleton is named, or known by its node count."""
    n = len(channels)
    types = [c.type.strip().lower() for c in channels]
    conf_idx = [i for i, t in enumerate(types) if t == "confidence"]
    if conf_idx:
        nodes = len(conf_idx)
        pos_idx = np.array([i for i in range(n) if i not in set(conf_idx)])
    elif n % 3 == 0 and (n // 3 in _SKELETON_BY_NODES or skeleton):
        nodes, pos_idx = n // 3, np.arange(n)
    elif n % 4 == 0 and n // 4 in _SKELETON_BY_NODES:
        nodes = n // 4
        pos_idx = np.array([i for i in range(n) if i % 4 != 3])
        conf_idx = list(range(3, n, 4))
    else:
        raise DexemgError(
            f"LSL glove stream has {n} channels; expected 75 (manus-25 × xyz), 63 "
            "(mediapipe-21 × xyz) or the same with a Confidence channel per node"
        )
    if len(pos_idx) != 3 * nodes:
        raise DexemgError(
            f"LSL glove stream has {len(pos_idx)} position channels for {nodes} nodes; "
            "expected three (x, y, z) per node"
        )
    name = skeleton or _SKELETON_BY_NODES.get(nodes, "")
    if not name:
        raise DexemgError(
            f"LSL glove stream has {nodes} nodes; pass a skeleton with that many keypoints"
        )
    factor = _unit_factor(
        [channels[i].unit for i in pos_idx], _LENGTH_FACTORS_TO_M, 1.0, "glove"
    )
    return _Layout(factor, pos_idx, np.array(conf_idx) if conf_idx else None, name, nodes)


@dataclass
class LslSource:
    """One LSL inlet read as a `Source` of `kind`; see the module docstring for conventions."""

    kind: StreamKind
    query: str
    resolve_timeout_s: float = 5.0
    correction_interval_s: float = 5.0
    buffer_s: int = 360  # inlet buffer; a reader pausing longer than this loses the oldest data
    skeleton: str = ""
    name: str = ""
    offsets: list[ClockOffset] = field(default_factory=list)
    dropped_samples: int = 0
    _inlet: object | None = None
    _info: dict = field(default_factory=dict)
    _layout: _Layout | None = None
    _seq: int = 0
    _rate_hz: float = 0.0
    _offset_s: float = 0.0
    _host_minus_lsl_s: float = 0.0
    _next_correction: float = 0.0
    _last_stamp_s: float | None = None

    def __post_init__(self) -> None:
        self._predicate = parse_query(self.query)
        if not self.name:
            self.name = f"lsl:{self.query}"

    def start(self) -> None:
        """Resolve the stream, open the inlet and take the first clock offset."""
        import pylsl

        found = pylsl.resolve_bypred(self._predicate, 1, self.resolve_timeout_s)
        if not found:
            raise DexemgError(
                f"no LSL stream matches {self.query!r} within {self.resolve_timeout_s:g} s; "
                "check that the outlet is running on this network (try `lsl:type=EMG`)"
            )
        if len(found) > 1:
            log.warning("%d LSL streams match %r; using the first", len(found), self.query)
        inlet = pylsl.StreamInlet(
            found[0], max_buflen=self.buffer_s, recover=True, processing_flags=0
        )
        try:
            full = inlet.info(timeout=self.resolve_timeout_s)
        except pylsl.TimeoutError as exc:
            raise DexemgError(
                f"LSL stream {self.query!r} was found but did not answer; is it still running?"
            ) from exc
        count = full.channel_count()
        channels = _channels(full, count)
        self._layout = plan_layout(self.kind, channels, self.skeleton)
        self._rate_hz = float(full.nominal_srate())
        self._info = {
            "driver": "lsl",
            "query": self.query,
            "lsl_name": full.name(),
            "lsl_type": full.type(),
            "source_id": full.source_id(),
            "hostname": full.hostname(),
            "uid": full.uid(),
            "channel_count": count,
            "channel_labels": [c.label for c in channels],
            "nominal_srate_hz": self._rate_hz,
            "channel_format": _FORMATS.get(full.channel_format(), str(full.channel_format())),
        }
        if self._layout.skeleton:
            self._info["skeleton"] = self._layout.skeleton
        inlet.open_stream(timeout=self.resolve_timeout_s)
        self._inlet = inlet
        self._refresh_clock(first=True)

    def _refresh_clock(self, first: bool = False) -> None:
        """Re-measure the sender→receiver offset; on a timeout keep the previous one."""
        import pylsl

        assert self._inlet is not None
        self._host_minus_lsl_s = time.time() - pylsl.local_clock()
        try:
            offset = self._inlet.time_correction(  # type: ignore[attr-defined]
                timeout=self.resolve_timeout_s if first else 0.5
            )
        except pylsl.TimeoutError as exc:
            if first:
                raise DexemgError(
                    f"LSL stream {self.query!r} did not answer the clock-offset query"
                ) from exc
            log.warning("LSL time_correction timed out for %s; keeping the last offset", self.name)
        else:
            self._offset_s = float(offset)
            self.offsets.append(ClockOffset(time.time_ns(), self._offset_s))
        self._next_correction = time.monotonic() + self.correction_interval_s

    def info(self) -> dict:
        """Stream description and clock offsets, for the session's `devices` metadata."""
        out = dict(self._info)
        if self.offsets:
            vals = [o.offset_s for o in self.offsets]
            out["clock_offset_s"] = self.offsets[0].offset_s
            out["clock_offset_last_s"] = vals[-1]
            out["clock_offset_min_s"] = min(vals)
            out["clock_offset_max_s"] = max(vals)
            out["clock_offset_count"] = len(vals)
        return out

    def read(self, timeout_s: float) -> list[Chunk]:
        """Pull everything buffered (waiting up to `timeout_s` for the first sample)."""
        import pylsl

        if self._inlet is None or self._layout is None:
            raise DexemgError(f"LSL source {self.name} was read before start()")
        if time.monotonic() >= self._next_correction:
            self._refresh_clock()
        try:
            samples, stamps = self._inlet.pull_chunk(  # type: ignore[attr-defined]
                timeout=timeout_s, max_samples=4096, min_samples=1, as_numpy=True
            )
        except pylsl.LostError as exc:
            raise DexemgError(f"LSL stream {self.name} was lost (outlet closed)") from exc
        if len(stamps) == 0:
            return []
        stamps = np.asarray(stamps, dtype=np.float64)
        gap_samples = self._count_gap(stamps)
        if gap_samples:
            self.dropped_samples += gap_samples
            self._seq += 1  # a seq jump tells consumers data went missing here
        t_ns = np.round((stamps + self._offset_s + self._host_minus_lsl_s) * 1e9).astype(np.int64)
        chunk = self._to_chunk(t_ns, np.asarray(samples, dtype=np.float64))
        self._seq += 1
        return [chunk]

    def _count_gap(self, stamps: np.ndarray) -> int:
        """Samples missing between and within pulls of a regular stream (0 for irregular).

        Outlets usually stamp a chunk when they push it, so stamps jitter by the sender's
        scheduling; only gaps longer than `GAP_S` (an outage, a reconnect) count as lost data.
        """
        prev = self._last_stamp_s
        self._last_stamp_s = float(stamps[-1])
        if self._rate_hz <= 0:
            return 0
        seq = stamps if prev is None else np.concatenate(([prev], stamps))
        steps = np.diff(seq)
        long = steps[steps > max(GAP_S, 1.5 / self._rate_hz)]
        return int((np.round(long * self._rate_hz) - 1).sum())

    def _to_chunk(self, t_ns: np.ndarray, raw: np.ndarray) -> Chunk:
        layout = self._layout
        assert layout is not None
        n = raw.shape[0]
        seq = self._seq
        if self.kind == "emg":
            values = (raw[:, layout.columns] * layout.scale).astype(np.float32)
            return Chunk("emg", t_ns, values, self._rate_hz, seq)
        if self.kind == "wrist":
            position_m, quat_xyzw = mocap_to_pose(raw[:, layout.columns])
            values = np.concatenate([position_m * layout.scale, quat_xyzw], axis=1)
            norm = np.linalg.norm(values[:, 3:], axis=1, keepdims=True)
            ok = np.isfinite(values).all(axis=1) & (norm[:, 0] > 1e-9)
            if layout.confidence is not None:
                ok &= raw[:, layout.confidence[0]] > 0.5
            values[ok, 3:] /= norm[ok]
            return Chunk("wrist", t_ns[ok], values[ok], self._rate_hz, seq)
        positions = (raw[:, layout.columns] * layout.scale).reshape(n, layout.nodes, 3)
        valid = np.isfinite(positions).all(axis=2)
        if layout.confidence is not None:
            valid &= raw[:, layout.confidence] > 0.5
        positions = np.where(valid[..., None], positions, 0.0).astype(np.float32)
        return Chunk("keypoints", t_ns, positions, self._rate_hz, seq, valid)

    @property
    def skeleton_name(self) -> str:
        """Skeleton of a keypoints stream (`manus-25`, `mediapipe-21`); empty for other kinds."""
        return self._layout.skeleton if self._layout else self.skeleton

    @property
    def full_scale_uV(self) -> float | None:
        return None  # an LSL stream does not state its amplifier's range

    @property
    def exhausted(self) -> bool:
        return False

    def stop(self) -> None:
        """Close the inlet; safe to call twice."""
        if self._inlet is not None:
            try:
                self._inlet.close_stream()  # type: ignore[attr-defined]
            finally:
                self._inlet = None


def open_lsl(argument: str, kind: StreamKind, **options: object) -> LslSource:
    """Registry entry for `lsl:QUERY`; options: resolve_timeout_s, correction_interval_s,
    skeleton."""
    options.pop("clock", None)  # samples are stamped on the host clock by LSL itself
    allowed = {"resolve_timeout_s", "correction_interval_s", "skeleton", "buffer_s"}
    unknown = set(options) - allowed
    if unknown:
        raise DexemgError(f"unknown LSL source options {sorted(unknown)}")
    return LslSource(kind, argument, **options)  # type: ignore[arg-type]
