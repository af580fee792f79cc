"""The standard synthetic benchmark set used by training and evaluation.

Split (documented in docs/synthetic.md):
- train: users 0–2, sessions 0–2 each (armband rotations base_u + 0°, 10°, 25°);
- heldout_session: session 3 of each train user, donned at a rotation not seen in training
  (base_u + 17.5°, 7.5° from the nearest training donning), with its own impedance, band
  shift and interference like every session;
- heldout_user: user 3, sessions 0–1, never seen in training.
Seeds are the default 1000·user + session, so the set is identical on every machine.

Protocol: grasp trials per object category, then the `objects` block (one grasp-and-place of
each of the simulator benchmark's trained objects, with the posture its operator intends:
`synth.benchmark_objects`), in-hand rotation and free motion, repeated. The benchmark's unseen
objects never appear, so the simulator's unseen condition stays unseen.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dexemg_cli import __version__
from dexemg_cli.errors import DexemgError
from dexemg_cli.io_utils import check_output_dir, make_output_dir, write_text_atomic
from dexemg_cli.synth.config import Block, SynthConfig
from dexemg_cli.synth.engine import GENERATOR_VERSION
from dexemg_cli.synth.generate import generate, session_metadata

SPLITS = ("train", "heldout_session", "heldout_user")


@dataclass(frozen=True)
class PresetSession:
    user: int
    session: int
    split: str
    armband_rotation_deg: float


@dataclass(frozen=True)
class Preset:
    name: str
    duration_s: float
    protocol: tuple[Block, ...]
    sessions: tuple[PresetSession, ...]


def _benchmark_sessions() -> tuple[PresetSession, ...]:
    out = []
    for user in (0, 1, 2):
        base = float((7 * user) % 15)
        for session, offset in enumerate((0.0, 10.0, 25.0)):
            out.append(PresetSession(user, session, "train", base + offset))
        out.append(PresetSession(user, 3, "heldout_session", base + 17.5))
    out.append(PresetSession(3, 0, "heldout_user", 5.0))
    out.append(PresetSession(3, 1, "heldout_user", 25.0))
    return tuple(out)


BENCHMARK_PROTOCOL: tuple[Block, ...] = ("grasp", "objects", "rotate", "free")
BENCHMARK_PRESET = Preset("benchmark", 120.0, BENCHMARK_PROTOCOL, _benchmark_sessions())


def preset_configs(preset: Preset = BENCHMARK_PRESET) -> list[tuple[PresetSession, SynthConfig]]:
    """The SynthConfig of every session of a preset."""
    return [(s, SynthConfig(user=s.user, session=s.session, duration_s=preset.duration_s,
                            protocol=preset.protocol, armband_rotation_deg=s.armband_rotation_deg))
            for s in preset.sessions]


def _file_name(s: PresetSession) -> str:
    return f"u{s.user}_s{s.session}.mcap"


def _write_one(path: Path, cfg: SynthConfig, force: bool,
               progress: Callable[[float], None] | None = None) -> dict[str, Any]:
    """Generate one preset session into `path`; returns its metadata."""
    from dexemg_cli.session import SessionWriter  # the session layer, only when writing

    with SessionWriter(path, metadata=session_metadata(cfg), force=force,
                       flush_interval_s=None) as writer:  # byte-identical on every machine
        return generate(cfg, writer, progress)


def write_benchmark_preset(out_dir: str | os.PathLike[str], force: bool = False,
                           progress: Callable[[float], None] | None = None,
                           preset: Preset = BENCHMARK_PRESET) -> Path:
    """Write every session of the preset and a manifest.json into `out_dir`; returns its path.

    Refuses to overwrite any existing file unless `force`. `progress` gets the fraction done.
    """
    out = Path(out_dir)
    check_output_dir(out)
    configs = preset_configs(preset)
    manifest_path = out / "manifest.json"
    targets = [manifest_path] + [out / _file_name(s) for s, _ in configs]
    existing = [p.name for p in targets if p.exists()]
    if existing and not force:
        raise DexemgError(
            f"{out} already holds {', '.join(existing[:3])}{'…' if len(existing) > 3 else ''}; "
            "pass --force to overwrite"
        )
    make_output_dir(out)
    total_s = sum(c.duration_s for _, c in configs)
    metas: list[dict[str, Any]] = []
    done_s = 0.0
    for entry, cfg in configs:
        def sub(frac: float, base: float = done_s, dur: float = cfg.duration_s) -> None:
            if progress is not None:
                progress((base + frac * dur) / total_s)

        metas.append(_write_one(out / _file_name(entry), cfg, force, sub))
        done_s += cfg.duration_s
    entries: list[dict[str, Any]] = []
    for (s, cfg), meta in zip(configs, metas, strict=True):
        entries.append({
            "path": _file_name(s),
            "split": s.split,
            "user": s.user,
            "session": s.session,
            "subject_id": meta["subject_id"],
            "session_id": meta["session_id"],
            "seed": cfg.effective_seed,
            "duration_s": cfg.duration_s,
            "armband_rotation_deg": s.armband_rotation_deg,
            "protocol": list(cfg.protocol),
        })
    manifest = {
        "preset": preset.name,
        "manifest_version": 1,
        "generator_version": GENERATOR_VERSION,
        "software_version": __version__,
        "description": (
            "Synthetic benchmark: train on 'train'; report held-out-session accuracy on "
            "'heldout_session' (same users, new armband rotation) and cross-user accuracy on "
            "'heldout_user'."
        ),
        "emg_sample_rate_hz": configs[0][1].emg_rate_hz,
        "emg_channel_count": configs[0][1].emg_channel_count,
        "splits": {split: [e["path"] for e in entries if e["split"] == split] for split in SPLITS},
        "sessions": entries,
    }
    return write_text_atomic(manifest_path, json.dumps(manifest, indent=2) + "\n", force=True)


def read_manifest(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Load a preset manifest, with each session path made absolute; clear errors if broken."""
    path = Path(path)
    if path.is_dir():
        path = path / "manifest.json"
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise DexemgError(f"no manifest at {path}; write one with "
                          "`dexemg record --source synthetic --preset benchmark -o DIR`") from None
    except json.JSONDecodeError as exc:
        raise DexemgError(f"{path} is not valid JSON: {exc}") from None
    if not isinstance(manifest, dict) or "sessions" not in manifest or "splits" not in manifest:
        raise DexemgError(f"{path} is not a preset manifest (no 'sessions' / 'splits')")
    for entry in manifest["sessions"]:
        entry["path"] = str(path.parent / entry["path"])
    manifest["splits"] = {k: [str(path.parent / p) for p in v]
                          for k, v in manifest["splits"].items()}
    return manifest
