"""Grip effort decoded from EMG: its accuracy on a held-out session, and its teleop cost.

Held-out-session effort MAE and correlation for EMG2Pose (its effort head) and the ridge
baseline, and what the effort head costs the teleop model update.

synthesise two sessions of one synthetic user (two donnings; the grip-effort label is the
operator's grip force over the user's maximal grip) → retarget both → train EMG2Pose for a
fixed wall-clock budget, the ridge and the mean baseline on the first → `dexemg eval` on the
second (effort MAE and Pearson r overall and per task). Then the teleop model update (the
real loop on a simulated clock, benchmarks/teleop/teleop_latency.py's method) of the default-size
model with and without the effort head, stream and window mode, one thread.

    nice -n 10 .venv/bin/python benchmarks/train/effort.py --quick     # 90 s + 60 s, 60 s budget
    nice -n 10 .venv/bin/python benchmarks/train/effort.py             # 240 s + 120 s, 240 s budget
    nice -n 10 .venv/bin/python benchmarks/train/effort.py --quick --budget 180 --physiology v1 \
        --only accuracy                                             # effort.quick_budget180.json

Writes benchmarks/results/train/effort.json (effort.quick.json with --quick; a --budget S run
adds `budgetS` to the variant: effort.quick_budget180.json; --variant NAME writes
effort.NAME.json).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402
from benchmarks.teleop.teleop_latency import update_times, write_emg_session  # noqa: E402
from dexemg_cli.evaluate.runner import evaluate  # noqa: E402
from dexemg_cli.hands import wave22  # noqa: E402
from dexemg_cli.model import Checkpoint, ModelConfig, save_checkpoint  # noqa: E402
from dexemg_cli.model.checkpoint import build_module  # noqa: E402
from dexemg_cli.model.hand import wave22_fingerprint  # noqa: E402
from dexemg_cli.retarget.pipeline import retarget_session  # noqa: E402
from dexemg_cli.session import SessionWriter  # noqa: E402
from dexemg_cli.synth import generate, load_synth_config, session_metadata  # noqa: E402
from dexemg_cli.train.config import TrainConfig  # noqa: E402
from dexemg_cli.train.loop import train  # noqa: E402


def log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def record(folder: Path, session: int, seconds: float, physiology: str) -> Path:
    config = load_synth_config(None, user=0, session=session, duration_s=seconds,
                               physiology=physiology)
    raw = folder / f"u000-s{session:03d}.mcap"
    with SessionWriter(raw, metadata=session_metadata(config)) as w:
        generate(config, w)
    labelled = folder / f"u000-s{session:03d}.retargeted.mcap"
    retarget_session(raw, labelled)
    return labelled


def effort_rows(results) -> dict:
    """Effort figures per model of an `EvalResults`."""
    out = {}
    for m in results.models:
        e = dict(m.effort)
        out[m.name] = e if not e.get("available") else {
            "mae": e["mae"], "pearson_r": e["pearson_r"], "frames": e["frames"],
            "mean_label": e["mean_label"], "mean_pred": e["mean_pred"],
            "per_task": e["per_task"],
            "active_pose_mae_rad": m.metrics["active"]["mae_rad"]}
    return out


def accuracy(tmp: Path, args: argparse.Namespace, physiology: str) -> dict:
    train_s, test_s, budget = ((90.0, 60.0, 60.0) if args.quick else (240.0, 120.0, 240.0))
    budget = args.budget or budget
    folder = tmp / physiology
    folder.mkdir()
    log(f"{physiology}: recording and retargeting {train_s:g} s + {test_s:g} s")
    train_path = record(folder, 0, train_s, physiology)
    test_path = record(folder, 1, test_s, physiology)
    config = TrainConfig()
    log(f"{physiology}: training EMG2Pose for {budget:g} s")
    t0 = time.perf_counter()
    net = train([train_path], folder / "net", config, device="cpu", time_budget_s=budget)
    net_s = time.perf_counter() - t0
    ridge = train([train_path], folder / "ridge", config, kind="ridge")
    mean = train([train_path], folder / "mean", config, kind="mean")
    ev = evaluate([net.best_path, ridge.best_path, mean.best_path], [test_path])
    rows = effort_rows(ev.results)
    for name, r in rows.items():
        if r.get("mae") is not None:
            log(f"{physiology} {name}: effort MAE {r['mae']:.4f}, r {r['pearson_r']}")
    return {"physiology": physiology, "train_s": train_s, "test_s": test_s,
            "budget_s": budget, "train_wall_s": round(net_s, 1),
            "epochs": len(net.history), "models": rows}


def default_checkpoint(path: Path, effort: bool) -> Path:
    """The default-size model (seeded weights: the compute of a trained one) for wave22, with
    or without the effort head; the shared weights are identical."""
    cfg = dataclasses.replace(ModelConfig(), effort_head=effort)
    names = wave22.joint_names("right")
    lower, upper = wave22.joint_limits("right")
    rest = np.clip(np.full(22, 0.2), lower, upper)
    torch.manual_seed(0)
    module = build_module(cfg, rest)
    return save_checkpoint(Checkpoint(
        "emg2pose", cfg, names, np.zeros(8), np.full(8, 40.0), rest, module=module,
        info={"note": "untrained, for timing", "hand": wave22_fingerprint("right")}), path)


def push_cost(plain: Path, effort: Path, pushes: int) -> list[dict]:
    """CPU time (thread_time) of one StreamingPredictor / WindowPredictor push of a 20 ms
    packet, the two models interleaved push by push, so machine load hits both alike."""
    from dexemg_cli.model import StreamingPredictor, WindowPredictor, load_checkpoint

    emg = np.random.default_rng(0).normal(0, 40, (pushes * 10 + 10, 8)).astype(np.float32)
    rows = []
    for cls in (StreamingPredictor, WindowPredictor):
        preds = {name: cls(load_checkpoint(path)) for name, path in
                 (("without head", plain), ("with effort head", effort))}
        times = {name: [] for name in preds}
        for i in range(pushes):
            chunk = emg[i * 10:(i + 1) * 10]
            for name, pred in preds.items():
                t0 = time.thread_time_ns()
                pred.push(chunk)
                times[name].append((time.thread_time_ns() - t0) / 1e6)
        for name, t in times.items():
            t = np.asarray(t[50:])
            rows.append({"predictor": cls.__name__, "model": name, "pushes": int(t.size),
                         "cpu_ms_p50": float(np.median(t)),
                         "cpu_ms_p99": float(np.percentile(t, 99))})
            log(f"push {cls.__name__} {name}: cpu p50 {rows[-1]['cpu_ms_p50']:.3f} ms, p99 "
                f"{rows[-1]['cpu_ms_p99']:.3f} ms")
    return rows


def update_cost(tmp: Path, ticks: int) -> list[dict]:
    plain = default_checkpoint(tmp / "plain.pt", effort=False)
    effort = default_checkpoint(tmp / "effort.pt", effort=True)
    session = write_emg_session(tmp / "emg.mcap", ticks / 50 + 4)
    rows = []
    for mode in ("stream", "window"):
        for name, model in (("without head", plain), ("with effort head", effort)):
            row = update_times(model, session, mode, 1, ticks)
            row["model"] = name
            rows.append(row)
            log(f"update {mode} {name}: p50 {row['update_ms_p50']:.3f} ms, p99 "
                f"{row['update_ms_p99']:.3f} ms (cpu p99 {row['update_cpu_ms_p99']:.3f})")
    return rows, push_cost(plain, effort, ticks)


def variant(args: argparse.Namespace) -> str | None:
    """The results variant: --variant, else `quick` and/or `budgetS` for a --budget run, so
    that a run under another budget never overwrites the default one."""
    if args.variant:
        return args.variant
    parts = (["quick"] if args.quick else []) + ([f"budget{args.budget:g}"] if args.budget
                                                  else [])
    return "_".join(parts) or None


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "90 s + 60 s sessions, a 60 s budget, 1000 ticks")
    ap.add_argument("--physiology", default="v1,v2", help="comma-separated: v1, v2")
    ap.add_argument("--budget", type=float, help="EMG2Pose training budget in s (default 60 "
                    "quick, 240 full); results go to effort.[quick_]budgetS.json")
    ap.add_argument("--ticks", type=int, default=3000,
                    help="teleop ticks and predictor pushes of the update cost")
    ap.add_argument("--only", choices=("accuracy", "update"),
                    help="one part; the other is kept from the existing results file")
    args = common.parse(ap, {"ticks": 1000})
    torch.set_num_threads(1)
    out = common.results_path(__file__, variant=variant(args))
    old = json.loads(out.read_text()) if args.only and out.is_file() else {}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        runs = old.get("accuracy", []) if args.only == "update" else [
            accuracy(tmp, args, p.strip()) for p in args.physiology.split(",") if p.strip()]
        cost, push = ((old.get("teleop_update", []), old.get("predictor_push", []))
                      if args.only == "accuracy" else update_cost(tmp, args.ticks))
    print(f"{'physiology':10} {'model':9} {'effort MAE':>10} {'r':>6} {'grasp MAE':>9} "
          f"{'grasp r':>7} {'rotate r':>8} {'free r':>7}")

    def f(v, d=3):
        return "–" if v is None else f"{v:.{d}f}"
    for run in runs:
        for name, r in run["models"].items():
            if r.get("mae") is None:
                print(f"{run['physiology']:10} {name:9} {'n/a':>10}  ({r.get('reason', '')})")
                continue
            t = r["per_task"]
            print(f"{run['physiology']:10} {name:9} {f(r['mae'], 4):>10} {f(r['pearson_r']):>6} "
                  f"{f(t['grasp']['mae'], 4):>9} {f(t['grasp']['pearson_r']):>7} "
                  f"{f(t['rotate']['pearson_r']):>8} {f(t['free']['pearson_r']):>7}")
    print(f"\n{'mode':7} {'model':17} {'update p50 ms':>13} {'p99 ms':>7} {'cpu p99 ms':>10}")
    for r in cost:
        print(f"{r['mode']:7} {r['model']:17} {r['update_ms_p50']:>13.3f} "
              f"{r['update_ms_p99']:>7.3f} {r['update_cpu_ms_p99']:>10.3f}")
    print(f"\n{'predictor':18} {'model':17} {'push cpu p50 ms':>15} {'p99 ms':>7}")
    for r in push:
        print(f"{r['predictor']:18} {r['model']:17} {r['cpu_ms_p50']:>15.3f} "
              f"{r['cpu_ms_p99']:>7.3f}")
    doc = {
        "quick": args.quick, "accuracy": runs, "teleop_update": cost, "predictor_push": push,
        "machine": platform.processor() or platform.machine(),
        "cores": len(os.sched_getaffinity(0)), "python": sys.version.split()[0],
        "torch": torch.__version__, "load_average_1min_at_end": os.getloadavg()[0],
        "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "units": "effort: share of the user's maximal grip (0-1); update: ms per teleop tick",
    }
    common.write_results(out, doc, started)  # numpy floats as numbers, the rest as text


if __name__ == "__main__":
    main()
