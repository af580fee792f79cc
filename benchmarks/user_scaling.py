"""Cross-user scaling: held-out-user active-frame MAE against the number of training users,
with the training time, EMG2Pose (fixed epochs) and ridge on the same sessions.

Training users are drawn, in this order, from synthetic users 0, 1, 3, 4, 5, 6, 9-14 (one 60 s
session each);
users 2, 7 and 8 are never trained on and are the test set.

    .venv/bin/python benchmarks/user_scaling.py                  # 1, 3, 6, 12 users, 40 epochs
    .venv/bin/python benchmarks/user_scaling.py --users 1,2,4,6 --epochs 60

Writes benchmarks/results/user_scaling.json and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
sys.path.insert(0, str(ROOT / "benchmarks"))
POOL = (0, 1, 3, 4, 5, 6, 9, 10, 11, 12, 13, 14)
TEST_USERS = (2, 7, 8)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--users", default="1,3,6,12")
    ap.add_argument("--epochs", type=int, default=40)
    ap.add_argument("--data", type=Path, default=ROOT / "runs" / "model_study")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    from model_study import active_row, make_data, train_config

    from dexemg_cli.train.loop import train

    counts = [int(n) for n in args.users.split(",")]
    plan = [("A", u, 0, "train") for u in POOL[:max(counts)]] + [
        ("A", u, 0, "test") for u in TEST_USERS]
    entries = make_data(args.data, 60.0, 1, plan)
    test = [e["labelled"] for e in entries if e["role"] == "test"]
    pool = [e["labelled"] for e in entries if e["role"] == "train"]
    rows = []
    for n in counts:
        t0 = time.perf_counter()
        net = train(pool[:n], args.data / f"scale_{n}users", train_config({}, 0, args.epochs),
                    force=True, device="cpu")
        train_s = time.perf_counter() - t0
        ridge = train(pool[:n], args.data / f"scale_{n}users_ridge", train_config({}, 0),
                      "ridge", force=True)
        r = active_row({"emg2pose": net.best_path, "ridge": ridge.best_path}, test)
        rows.append({"users": n, "train_s": train_s, "epochs": len(net.history), **r})
        print(f"{n} user(s): EMG2Pose {r['emg2pose']['active']:.3f} rad in {train_s:.0f} s, "
              f"ridge {r['ridge']['active']:.3f}", flush=True)
        RESULTS.mkdir(parents=True, exist_ok=True)
        (RESULTS / "user_scaling.json").write_text(json.dumps({
            "benchmark": "user_scaling", "epochs": args.epochs, "test_users": TEST_USERS,
            "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                        "load_avg": os.getloadavg()}, "rows": rows}, indent=2) + "\n")
    print("| training users | EMG2Pose active | grasp | rotate | ridge active | train s |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        e, rd = r["emg2pose"], r["ridge"]
        print(f"| {r['users']} | {e['active']:.3f} | {e['grasp']:.3f} | {e['rotate']:.3f} | "
              f"{rd['active']:.3f} | {r['train_s']:.0f} |")


if __name__ == "__main__":
    main()
