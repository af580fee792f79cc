"""Grip effort decoded from EMG: held-out-session effort MAE and correlation for EMG2Pose (its
effort head) and the ridge baseline, and what the effort head costs the teleop model update.

synthesise two sessions of one synthetic user (two donnings; the grip-effort label is the
operator's grip force over the user's maximal grip) → retarget both → train EMG2Pose for a
fixed wall-clock budget, the ridge and the mean baseline on the first → `dexemg eval` on the
second (effort MAE and Pearson r overall and per task). Then the teleop model update (the
real loop on a simulated clock, benchmarks/teleop_latency.py's method) of the default-size
model with and without the effort head, stream and window mode, one thread.

    nice -n 10 .venv/bin/python benchmarks/effort.py --quick     # 90 s + 60 s, 60 s budget
    nice -n 10 .venv/bin/python benchmarks/effort.py             # 240 s + 120 s, 240 s budget

Writes benchmarks/results/effort.json (effort_quick.json with --quick).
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

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).parent))
from teleop_latency import default_checkpoint, update_times, write_emg_session  # noqa: E402

from dexemg_cli.evaluate.runner import evaluate  # noqa: E402
from dexemg_cli.model import load_checkpoint, save_checkpoint  # noqa: E402
from dexemg_cli.model.checkpoint import build_module  # noqa: E402
from dexemg_cli.retarget.pipeline import retarget_session  # noqa: E402
from dexemg_cli.session import SessionWriter  # noqa: E402
from dexemg_cli.synth import generate, load_synth_config, session_metadata  # noqa: E402
from dexemg_cli.train.config import TrainConfig  # noqa: E402
from dexemg_cli.train.loop import train  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"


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


def effort_rows(results: dict) -> dict:
    out = {}
    for m in results["models"]:
        e = m["effort"]
        out[m["name"]] = e if not e.get("available") else {
            "mae": e["mae"], "pearson_r": e["pearson_r"], "frames": e["frames"],
            "mean_label": e["mean_label"], "mean_pred": e["mean_pred"],
            "per_task": e["per_task"],
            "active_pose_mae_rad": m["metrics"]["active"]["mae_rad"]}
    return out


def accuracy(tmp: Path, args: argparse.Namespace, physiology: str) -> dict:
    train_s, test_s, budget = ((90.0, 60.0, 60.0) if args.quick else (240.0, 120.0, 240.0))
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


def with_effort_head(src: Path, dst: Path) -> Path:
    ckpt = load_checkpoint(src)
    cfg = dataclasses.replace(ckpt.config, effort_head=True)
    torch.manual_seed(1)
    module = build_module(cfg, ckpt.rest_pose_rad)
    module.load_state_dict({**module.state_dict(), **ckpt.module.state_dict()})
    return save_checkpoint(dataclasses.replace(ckpt, config=cfg, module=module), dst)


def update_cost(tmp: Path, ticks: int) -> list[dict]:
    plain = default_checkpoint(tmp / "plain.pt")
    effort = with_effort_head(plain, tmp / "effort.pt")
    session = write_emg_session(tmp / "emg.mcap", ticks / 50 + 4)
    rows = []
    for mode in ("stream", "window"):
        for name, model in (("without head", plain), ("with effort head", effort)):
            row = update_times(model, session, mode, 1, ticks)
            row["model"] = name
            rows.append(row)
            log(f"update {mode} {name}: p50 {row['update_ms_p50']:.3f} ms, p99 "
                f"{row['update_ms_p99']:.3f} ms (cpu p99 {row['update_cpu_ms_p99']:.3f})")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short sessions and budget")
    ap.add_argument("--physiology", default="v1,v2", help="comma-separated: v1, v2")
    args = ap.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        runs = [accuracy(tmp, args, p.strip()) for p in args.physiology.split(",") if p.strip()]
        cost = update_cost(tmp, 1000 if args.quick else 3000)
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
    out = RESULTS / ("effort_quick.json" if args.quick else "effort.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "quick": args.quick, "command": "benchmarks/effort.py" + (" --quick" if args.quick
                                                                  else ""),
        "accuracy": runs, "teleop_update": cost,
        "machine": platform.processor() or platform.machine(),
        "cores": len(os.sched_getaffinity(0)), "python": sys.version.split()[0],
        "torch": torch.__version__, "load_average_1min_at_end": os.getloadavg()[0],
        "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "units": "effort: share of the user's maximal grip (0-1); update: ms per teleop tick",
    }, indent=2, default=lambda v: float(v) if isinstance(v, np.floating) else str(v)) + "\n")
    print(f"\nwrote {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
