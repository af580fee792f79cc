"""A checkpoint's provenance and training summary as typed, frozen data.

Why: the file stores it as a plain dictionary (`info` in the checkpoint, so `torch.load` with
`weights_only=True` reads it and older files stay readable), and readers used to reach into
that dictionary through chains of `.get()`. `CheckpointInfo.from_dict` reads and checks it once
on load (a missing or ill-typed field is a one-line DexemgError naming it); everything after
that uses attributes. `to_dict` writes the same dictionary back: a file loads into the same
fields it was saved from, keys this version does not know are kept as read (`extra`), and a
top-level field the file did not have is not added.

Every field is optional: checkpoints written before a field existed simply lack it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from dexemg_cli.errors import DexemgError

SPLITS = ("train", "val", "test")
_DAMAGED = "the checkpoint is damaged; re-train it or use another file"


def _type_error(where: str, key: str, value: Any, expected: str) -> DexemgError:
    return DexemgError(f"{where}: {key} is {type(value).__name__}, expected {expected}; "
                       f"{_DAMAGED}")


def _missing(where: str, key: str) -> DexemgError:
    return DexemgError(f"{where}: {key} is missing; {_DAMAGED}")


def _str(d: Mapping[str, Any], key: str, where: str, required: bool = False) -> str | None:
    if key not in d or (d[key] is None and not required):
        if required:
            raise _missing(where, key)
        return None
    if not isinstance(d[key], str):
        raise _type_error(where, key, d[key], "text")
    return d[key]


def _int(d: Mapping[str, Any], key: str, where: str) -> int | None:
    v = d.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int):
        raise _type_error(where, key, v, "a whole number")
    return v


def _float(d: Mapping[str, Any], key: str, where: str) -> float | None:
    v = d.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise _type_error(where, key, v, "a number")
    return v


def _names(v: Any, key: str, where: str) -> tuple[str, ...]:
    if not isinstance(v, list | tuple) or not all(isinstance(s, str) for s in v):
        raise _type_error(where, key, v, "a list of names")
    return tuple(v)


def _mapping(d: Mapping[str, Any], key: str, where: str) -> Mapping[str, Any] | None:
    v = d.get(key)
    if v is None:
        return None
    if not isinstance(v, Mapping):
        raise _type_error(where, key, v, "a table")
    return v


@dataclass(frozen=True)
class SessionSplits:
    """Session ids per split (each sorted), as training assigned them."""

    train: tuple[str, ...] = ()
    val: tuple[str, ...] = ()
    test: tuple[str, ...] = ()

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], where: str) -> SessionSplits:
        return cls(**{s: _names(d[s], f"sessions.{s}", where) for s in SPLITS if s in d})

    def to_dict(self) -> dict[str, list[str]]:
        return {"train": list(self.train), "val": list(self.val), "test": list(self.test)}


@dataclass(frozen=True)
class SplitRange:
    """One session's frames in one split: [start_frame, stop_frame) and how many of them are
    labelled (usable for training)."""

    session_id: str
    subject_id: str | None = None
    path: str | None = None
    start_frame: int | None = None
    stop_frame: int | None = None
    labelled_frames: int | None = None

    @classmethod
    def from_dict(cls, d: Any, where: str) -> SplitRange:
        if not isinstance(d, Mapping):
            raise _type_error(where, "split range", d, "a table")
        session_id = _str(d, "session_id", where, required=True)
        assert session_id is not None
        return cls(session_id, _str(d, "subject_id", where), _str(d, "path", where),
                   _int(d, "start_frame", where), _int(d, "stop_frame", where),
                   _int(d, "labelled_frames", where))

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"session_id": self.session_id}
        for key in ("subject_id", "path", "start_frame", "stop_frame", "labelled_frames"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        return out


@dataclass(frozen=True)
class SplitSummary:
    """How the data was split (`session`, `time` or `none`), the validation share, and the
    frames of every session in each split."""

    mode: str
    val_fraction: float | None = None
    train: tuple[SplitRange, ...] = ()
    val: tuple[SplitRange, ...] = ()
    test: tuple[SplitRange, ...] = ()

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], where: str) -> SplitSummary:
        mode = _str(d, "mode", f"{where}: split", required=True)
        assert mode is not None
        ranges: dict[str, tuple[SplitRange, ...]] = {}
        for s in SPLITS:
            rows = d.get(s, [])
            if not isinstance(rows, list | tuple):
                raise _type_error(where, f"split.{s}", rows, "a list")
            ranges[s] = tuple(SplitRange.from_dict(r, f"{where}: split.{s}") for r in rows)
        return cls(mode, _float(d, "val_fraction", f"{where}: split"), **ranges)

    def labelled_frames(self, split: str) -> int:
        """Labelled frames over a split's sessions (0 where older files did not count them)."""
        return sum(r.labelled_frames or 0 for r in getattr(self, split))

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"mode": self.mode}
        if self.val_fraction is not None:
            out["val_fraction"] = self.val_fraction
        for s in SPLITS:
            out[s] = [r.to_dict() for r in getattr(self, s)]
        return out


@dataclass(frozen=True)
class InitProvenance:
    """What a fine-tuned model started from: the initial checkpoint's subjects, sessions and
    creation time (each None where that checkpoint did not record it)."""

    subjects: tuple[str, ...] | None = None
    sessions: SessionSplits | None = None
    created_utc: str | None = None

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], where: str) -> InitProvenance:
        where = f"{where}: init"
        sessions = _mapping(d, "sessions", where)
        subjects = d.get("subjects")
        return cls(None if subjects is None else _names(subjects, "subjects", where),
                   None if sessions is None else SessionSplits.from_dict(sessions, where),
                   _str(d, "created_utc", where))

    @classmethod
    def of(cls, info: CheckpointInfo) -> InitProvenance:
        return cls(info.subjects, info.sessions, info.created_utc)

    def to_dict(self) -> dict[str, Any]:
        return {"subjects": None if self.subjects is None else list(self.subjects),
                "sessions": None if self.sessions is None else self.sessions.to_dict(),
                "created_utc": self.created_utc}


@dataclass(frozen=True)
class Donning:
    """The armband rotation (channels) a calibration estimated, and the correlation it was
    found at (NaN where rotation was not estimated)."""

    rotation_channels: float
    correlation: float

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], where: str) -> Donning:
        where = f"{where}: donning"
        for key in ("rotation_channels", "correlation"):
            if d.get(key) is None:
                raise _missing(where, key)
        rot, corr = _float(d, "rotation_channels", where), _float(d, "correlation", where)
        assert rot is not None and corr is not None
        return cls(rot, corr)

    def to_dict(self) -> dict[str, float]:
        return {"rotation_channels": self.rotation_channels, "correlation": self.correlation}


@dataclass(frozen=True)
class Conversion:
    """One exact conversion to another hand's joint convention: the joints negated, the hand
    it came from, the fingerprint digest it now carries, when and by which version."""

    negated_joints: tuple[str, ...]
    from_hand: str
    to_digest: str
    package_version: str | None = None
    utc: str | None = None

    @classmethod
    def from_dict(cls, d: Any, where: str) -> Conversion:
        where = f"{where}: conversions"
        if not isinstance(d, Mapping):
            raise _type_error(where, "record", d, "a table")
        if "negated_joints" not in d:
            raise _missing(where, "negated_joints")
        from_hand = _str(d, "from", where, required=True)
        to_digest = _str(d, "to_digest", where, required=True)
        assert from_hand is not None and to_digest is not None
        return cls(_names(d["negated_joints"], "negated_joints", where), from_hand, to_digest,
                   _str(d, "package_version", where), _str(d, "utc", where))

    def to_dict(self) -> dict[str, Any]:
        return {"negated_joints": list(self.negated_joints), "from": self.from_hand,
                "to_digest": self.to_digest, "package_version": self.package_version,
                "utc": self.utc}


def _fingerprint(v: Any, where: str) -> dict[str, Any]:
    """A hand fingerprint (`dexemg_cli.hands.fingerprint`), checked for the fields every
    comparison reads: name, digest and joints."""
    if not isinstance(v, Mapping):
        raise _type_error(where, "hand", v, "a hand fingerprint table")
    for key in ("name", "digest"):
        _str(v, key, f"{where}: hand", required=True)
    if not isinstance(v.get("joints"), Mapping):
        raise (_missing(f"{where}: hand", "joints") if "joints" not in v else
               _type_error(f"{where}: hand", "joints", v["joints"], "a table of joints"))
    return dict(v)


# The order `to_dict` writes the known keys in (training's order); unknown keys follow.
_KEYS = ("package_version", "git_commit", "kind", "created_utc", "train_config", "sessions",
         "subjects", "split", "epoch", "limit_s", "hand", "init", "donning", "conversions",
         "val_mae_rad")


@dataclass(frozen=True)
class CheckpointInfo:
    """Provenance and training summary of a checkpoint.

    package_version, git_commit: what wrote it. kind: the model kind trained. created_utc: ISO
    time of writing. train_config: the resolved training configuration as written
    (`TrainConfig.to_dict()`; a plain table, since the model layer does not know training).
    sessions / subjects / split: what it was trained and validated on. epoch: the epoch the
    weights are from (1 for a fitted baseline). limit_s: training data cut to this many
    seconds (calibration). hand: the fingerprint of the hand its labels belong to (None in
    files older than fingerprints). init: what a fine-tuned model started from. donning: the
    last calibration's armband rotation. conversions: exact conversions to another hand's
    convention, oldest first. val_mae_rad: validation MAE of these weights (None without a
    validation split). extra: keys this version does not know, kept as read.
    """

    package_version: str | None = None
    git_commit: str | None = None
    kind: str | None = None
    created_utc: str | None = None
    train_config: Mapping[str, Any] | None = None
    sessions: SessionSplits | None = None
    subjects: tuple[str, ...] | None = None
    split: SplitSummary | None = None
    epoch: int | None = None
    limit_s: float | None = None
    hand: dict[str, Any] | None = None
    init: InitProvenance | None = None
    donning: Donning | None = None
    conversions: tuple[Conversion, ...] = ()
    val_mae_rad: float | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, d: Any, where: str = "checkpoint") -> CheckpointInfo:
        """Read the `info` table of a checkpoint file; DexemgError naming a bad field."""
        if d is None:
            return cls()
        if not isinstance(d, Mapping):
            raise _type_error(where, "info", d, "a table")
        where_info = f"{where}: info"
        sessions, split = _mapping(d, "sessions", where_info), _mapping(d, "split", where_info)
        init, donning = _mapping(d, "init", where_info), _mapping(d, "donning", where_info)
        subjects, conversions = d.get("subjects"), d.get("conversions") or []
        if not isinstance(conversions, list | tuple):
            raise _type_error(where_info, "conversions", conversions, "a list")
        return cls(
            package_version=_str(d, "package_version", where_info),
            git_commit=_str(d, "git_commit", where_info),
            kind=_str(d, "kind", where_info),
            created_utc=_str(d, "created_utc", where_info),
            train_config=_mapping(d, "train_config", where_info),
            sessions=None if sessions is None else SessionSplits.from_dict(sessions, where_info),
            subjects=None if subjects is None else _names(subjects, "subjects", where_info),
            split=None if split is None else SplitSummary.from_dict(split, where_info),
            epoch=_int(d, "epoch", where_info),
            limit_s=_float(d, "limit_s", where_info),
            hand=None if d.get("hand") is None else _fingerprint(d["hand"], where_info),
            init=None if init is None else InitProvenance.from_dict(init, where_info),
            donning=None if donning is None else Donning.from_dict(donning, where_info),
            conversions=tuple(Conversion.from_dict(c, where_info) for c in conversions),
            val_mae_rad=_float(d, "val_mae_rad", where_info),
            extra={k: v for k, v in d.items() if k not in _KEYS},
        )

    def to_dict(self) -> dict[str, Any]:
        """The plain table the checkpoint file stores (absent fields stay absent; the
        validation MAE is written, None or not, wherever an epoch is)."""
        out: dict[str, Any] = {}
        for key in _KEYS:
            value = getattr(self, key)
            if key == "val_mae_rad" and (value is not None or self.epoch is not None):
                out[key] = value
            elif key == "conversions":
                if value:
                    out[key] = [c.to_dict() for c in value]
            elif value is None:
                continue
            elif key == "subjects":
                out[key] = list(value)
            elif hasattr(value, "to_dict"):
                out[key] = value.to_dict()
            elif key in ("train_config", "hand"):
                out[key] = dict(value)
            else:
                out[key] = value
        out.update(self.extra)
        return out

    @property
    def train_data_rules(self) -> Mapping[str, Any]:
        """The `data` table of the training configuration (empty where none was recorded)."""
        data = (self.train_config or {}).get("data")
        return data if isinstance(data, Mapping) else {}


def session_splits(ids: Mapping[str, Sequence[str]]) -> SessionSplits:
    """SessionSplits from split name → session ids (sorted, duplicates removed)."""
    return SessionSplits(**{s: tuple(sorted(set(ids.get(s, ())))) for s in SPLITS})
