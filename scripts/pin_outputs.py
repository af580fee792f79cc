"""Print what a behaviour-preserving refactor must leave unchanged, so two checkouts can be
diffed: run it with each one's `src` on PYTHONPATH and compare the two outputs.

    PYTHONPATH=old/src .venv/bin/python scripts/pin_outputs.py > before.txt
    PYTHONPATH=src     .venv/bin/python scripts/pin_outputs.py > after.txt
    diff before.txt after.txt          # empty: the same bytes, branch for branch

It covers the code split for readability: `dexemg eval` on the sample session (with a pinned
clock, so timings and the creation time are fixed: a digest of every report file and the
console text), `toml_config.describe` of every config field, `resolve_timing` over a grid of
clocks, the record panel for statuses that take every branch, 800 safety-layer ticks (no, the
real and a jumping projector) and tiny trainings (emg2pose, ridge, mean, and one that stops
early). `--no-train` skips the trainings (a minute or two of CPU).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import hashlib
import importlib
import inspect
import itertools
import sys
import tempfile
import time
import typing
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data"


def _digest(*parts: bytes) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(p)
    return h.hexdigest()[:16]


def pin_describe() -> None:
    from dexemg_cli import toml_config

    mods = ("model.config", "teleop.config", "retarget.config", "hands.imported",
            "train.config", "synth.config", "devices.recorder")
    for m in mods:
        mod = importlib.import_module(f"dexemg_cli.{m}")
        for name, cls in sorted(inspect.getmembers(mod, inspect.isclass)):
            if not dataclasses.is_dataclass(cls):
                continue
            hints = typing.get_type_hints(cls, include_extras=True)
            for f in dataclasses.fields(cls):
                for plural in (False, True):
                    print("describe", m, name, f.name, plural,
                          toml_config.describe(hints[f.name], plural))


def pin_timing() -> None:
    from dexemg_cli.errors import DexemgError
    from dexemg_cli.train.importer import resolve_timing

    n = 400
    jitter = np.random.default_rng(0).normal(0, 1e-6, n)
    cols = {"2k": np.arange(n) / 2000.0 + 5.0, "sec": np.floor(np.arange(n) / 2000.0) + 3,
            "whole": np.arange(n, dtype=float), "dec": -np.arange(n) / 2000.0,
            "const": np.zeros(n), "jit": np.arange(n) / 2000.0 + jitter,
            "30hz": np.arange(n) / 30.0, "nan0": np.r_[np.nan, np.arange(1, n) / 2000.0],
            "huge": np.arange(n) * 1e9}
    rates = (None, 0, -1, float("nan"), "x", 1e12, 2000.0, 2010.0, 1000.0, 10.0, 2e9)
    for (cname, col), rate, src in itertools.product(cols.items(), rates,
                                                     ("auto", "column", "attribute", "?")):
        try:
            t = resolve_timing({} if rate is None else {"sample_rate": rate}, col, src, "f")
            print("timing", cname, rate, src, repr(t.rate_hz), t.source,
                  _digest(np.asarray(t.t_ns).tobytes()), t.note)
        except DexemgError as exc:
            print("timing", cname, rate, src, "error", exc)


def pin_panel() -> None:
    from rich.console import Console

    from dexemg_cli.commands.record import _panel
    from dexemg_cli.devices.quality import EmgQuality
    from dexemg_cli.devices.recorder import Cue, RecorderStatus, StreamStatus

    q1 = EmgQuality(np.array([10.0, 200.5, 3.25]), np.array([0.0, 0.02, 0.5]), 50.0,
                    np.array([0.1, 0.4, 0.31]))
    q2 = EmgQuality(np.array([1.0, 2.0]), np.array([0.011, 0.0]), float("nan"),
                    np.array([0.0, 1.0]))
    streams = [StreamStatus("emg", "emg", "lsl:x", 1000, 10, 499.9, 500.0, 0, quality=q1),
               StreamStatus("glove", "glove", "openvr", 20, 2, 89.3, 90.0, 7, stalled=True),
               StreamStatus("wrist", "wrist", "tracker", 5, 1, 0.0, 100.0, 0, failed="gone"),
               StreamStatus("emg2", "emg", "gforce", 3, 1, 10.0, 500.0, 3, quality=q2)]
    a, b = Cue("make a fist", "grasp"), Cue("rest your hand", "rest")
    for s in (RecorderStatus(1.25, None, streams[:1], None, None, 0, 0, []),
              RecorderStatus(12.5, 60.0, streams, a, b, 0, 5, ["e1", "e2", "e3", "e4"]),
              RecorderStatus(30.0, 60.0, streams[1:3], a, None, 4, 5, ["only"]),
              RecorderStatus(61.0, 60.0, streams[3:], None, None, 5, 5, [])):
        c = Console(record=True, width=110, color_system="truecolor", force_terminal=True)
        c.print(_panel(s))
        print("panel", c.export_text(styles=True))


class _JumpyProjector:
    """Moves every 3rd command past the step cap, every 5th to NaN, the rest a little."""

    fallbacks, qp_failures = 0, 0

    def __init__(self) -> None:
        self.n = 0

    def project(self, q: np.ndarray, q_prev: np.ndarray) -> tuple[np.ndarray, bool]:
        self.n += 1
        if self.n % 5 == 0:
            return np.full_like(q, np.nan), True
        if self.n % 3 == 0:
            return q + 1.0, True
        return (q + 1e-4, True) if self.n % 2 else (q, False)


def pin_safety() -> None:
    from dexemg_cli.hands.robot import load_robot
    from dexemg_cli.teleop.config import TeleopConfig
    from dexemg_cli.teleop.projector import SafetyProjector
    from dexemg_cli.teleop.safety import SafetyLayer

    robot = load_robot("wave22", "right")
    cfg = TeleopConfig()
    lo, hi = robot.lower_rad, robot.upper_rad
    rest = np.clip(np.zeros(len(lo)), lo, hi)
    for projector in (None, SafetyProjector(robot=robot), _JumpyProjector()):
        rng = np.random.default_rng(7)
        layer = SafetyLayer(robot.joint_names, lo, hi, rest, cfg.safety, cfg.watchdog,
                            projector, robot.couplings)
        h = hashlib.sha256()
        t_ns = 1_000_000_000
        for k in range(800):
            t_ns += 10_000_000
            if k >= 20 and not 300 <= k < 420:  # a stall: hold, then rest
                layer.watchdog.feed(t_ns)
            target = None if k < 40 else rng.uniform(lo - 0.2, hi + 0.2)
            if target is not None and k % 57 == 0:
                target[3] = np.nan
            state = layer.step(target, t_ns, 0.01, k % 89 == 0)
            h.update(layer.command_rad.tobytes() + str(state).encode()
                     + str(layer.last_collision_changed).encode())
        print("safety", type(projector).__name__, h.hexdigest()[:16],
              dataclasses.asdict(layer.counters))


def pin_training(work: Path) -> None:
    sys.path.insert(0, str(ROOT))
    from dexemg_cli.model import load_checkpoint
    from dexemg_cli.train.config import config_from_dict
    from dexemg_cli.train.loop import train
    from tests.test_eval_cli import write_session

    session = write_session(work / "train.mcap", effort=True)
    cfg = config_from_dict({"model": {"lstm_hidden": 16, "lstm_layers": 1, "mlp_hidden": 16},
                            "optim": {"batch_size": 8, "windows_per_epoch": 32, "epochs": 6,
                                      "patience": 2}, "data": {"val_mode": "time"}})
    runs = (("emg2pose", "emg2pose", cfg), ("ridge", "ridge", cfg), ("mean", "mean", cfg),
            ("stuck", "emg2pose", cfg.with_overrides(lr=1e-12, epochs=10)))
    for tag, kind, c in runs:
        r = train([session], work / tag, c, kind=kind, device="cpu")
        for path in (r.best_path, r.last_path):
            ck = load_checkpoint(path)
            parts = [ck.emg_mean.tobytes(), ck.emg_std.tobytes(), ck.rest_pose_rad.tobytes()]
            parts += [k.encode() + v.numpy().tobytes()
                      for k, v in (ck.module.state_dict().items() if ck.module else ())]
            parts += [k.encode() + np.asarray(v).tobytes() for k, v in sorted(
                ck.baseline.items()) if not isinstance(v, dict | str)]
            info = ck.info if isinstance(ck.info, dict) else ck.info.to_dict()
            info = {k: v for k, v in info.items() if k not in ("created_utc", "git_commit")}
            print("train", tag, path.name, _digest(*parts), _digest(repr(sorted(
                info.items())).encode()))
        print("train", tag, r.stop_reason, [{k: v for k, v in e.items()
                                             if not k.endswith("_s") and k != "windows_per_s"}
                                            for e in r.history])


def pin_eval(work: Path) -> None:
    from typer.testing import CliRunner

    from dexemg_cli.cli import app

    cli = CliRunner()
    labelled = work / "sample.retargeted.mcap"
    r = cli.invoke(app, ["retarget", str(SAMPLE / "sample_session.mcap"), "-o", str(labelled)])
    assert r.exit_code == 0, r.output
    import dexemg_cli.evaluate.runner as runner

    class _Fixed(dt.datetime):
        @classmethod
        def now(cls, tz=None):  # type: ignore[override]
            return dt.datetime(2026, 12, 24, 12, 0, 0, tzinfo=tz)

    ticks = itertools.count()
    real_clock, real_datetime = time.perf_counter, runner.datetime
    time.perf_counter = lambda: next(ticks) * 0.25  # every timing field fixed
    runner.datetime = _Fixed  # type: ignore[misc]
    try:
        models = ["-m", str(SAMPLE / "emg2pose-synthetic.pt"),
                  "--baseline", str(SAMPLE / "ridge-synthetic.pt")]
        for tag, args in (("window", ["-o", str(work / "report")]),
                          ("stream", ["--mode", "stream", "--json"]),
                          ("quiet", [])):
            pre = ["--quiet"] if tag == "quiet" else []
            r = cli.invoke(app, [*pre, "eval", str(labelled), *models, *args],
                           env={"COLUMNS": "120"})
            print("eval", tag, r.exit_code, r.output.replace(str(work), "WORK"))
    finally:
        time.perf_counter, runner.datetime = real_clock, real_datetime
    for path in sorted((work / "report").iterdir()):
        print("eval file", path.name, _digest(path.read_bytes().replace(
            str(work).encode(), b"WORK")))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-train", action="store_true", help="skip the tiny trainings")
    args = parser.parse_args()
    pin_describe()
    pin_timing()
    pin_panel()
    pin_safety()
    with tempfile.TemporaryDirectory(prefix="dexemg-pin-") as tmp:
        pin_eval(Path(tmp))
        if not args.no_train:
            pin_training(Path(tmp))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
