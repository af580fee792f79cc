"""Cross-user scaling: held-out-user active-frame MAE against the number of training users,
with the training time, EMG2Pose (fixed epochs) and ridge on the same sessions.

Training users are drawn, in this order, from synthetic users 0, 1, 3, 4, 5, 6, 9-14 (one 60 s
session each); users 2, 7 and 8 are never trained on and are the test set. The network is the
model study's base (`model_study.train_config`: 400-sample window), so the rows stay
comparable with the study's.

    .venv/bin/python benchmarks/train/user_scaling.py            # 1, 3, 6, 12 users, 40 epochs
    .venv/bin/python benchmarks/train/user_scaling.py --users 1,2,4,6 --epochs 60
    .venv/bin/python benchmarks/train/user_scaling.py --append --first-seed 1 --seeds 2  # 2 more
    .venv/bin/python benchmarks/train/user_scaling.py --refit-ridge  # the ridge alone, as today

Writes benchmarks/results/train/user_scaling.json and prints a Markdown table.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

ROOT = common.ROOT
POOL = (0, 1, 3, 4, 5, 6, 9, 10, 11, 12, 13, 14)
TEST_USERS = (2, 7, 8)


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "1 and 3 training users, 2 epochs")
    ap.add_argument("--users", default="1,3,6,12")
    ap.add_argument("--epochs", type=int, default=40)
    ap.add_argument("--data", type=Path, default=ROOT / "runs" / "model_study")
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--append", action="store_true",
                    help="merge into the rows already in the results file (same users and "
                         "seed replaced)")
    ap.add_argument("--refit-ridge", action="store_true",
                    help="fit only the ridge again (current defaults) and put its figures in "
                         "the stored rows; the earlier ones are kept under ridge_before")
    args = common.parse(ap, {"users": "1,3", "epochs": 2})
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
    out = common.results_path(__file__, variant=common.default_variant(args))
    if args.refit_ridge:
        doc = json.loads(out.read_text())
        for n in counts:
            ridge = train(pool[:n], args.data / f"scale_{n}users_ridge", train_config({}, 0),
                          "ridge", force=True)
            figures = active_row({"ridge": ridge.best_path}, test)["ridge"]
            print(f"{n} user(s): ridge {figures['active']:.3f}", flush=True)
            for row in doc["rows"]:
                if row["users"] == n:
                    row.setdefault("ridge_before", row["ridge"])
                    row["ridge"] = figures
        doc["table"] = markdown(doc["rows"])
        common.write_results(out, doc, started)
        print(doc["table"])
        return
    rows = json.loads(out.read_text())["rows"] if args.append and out.is_file() else []
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        for n in counts:
            t0 = time.perf_counter()
            net = train(pool[:n], args.data / f"scale_{n}users_seed{seed}",
                        train_config({}, seed, args.epochs), force=True, device="cpu")
            train_s = time.perf_counter() - t0
            ridge = train(pool[:n], args.data / f"scale_{n}users_ridge", train_config({}, 0),
                          "ridge", force=True)
            r = active_row({"emg2pose": net.best_path, "ridge": ridge.best_path}, test)
            rows = [x for x in rows if (x["users"], x.get("seed", 0)) != (n, seed)]
            rows.append({"users": n, "seed": seed, "train_s": train_s,
                         "epochs": len(net.history), **r})
            print(f"{n} user(s), seed {seed}: EMG2Pose {r['emg2pose']['active']:.3f} rad in "
                  f"{train_s:.0f} s, ridge {r['ridge']['active']:.3f}", flush=True)
            common.write_results(out, {
                "benchmark": "user_scaling", "epochs": args.epochs, "test_users": TEST_USERS,
                "pool": POOL, "machine": {"platform": platform.platform(),
                                          "cpus": os.cpu_count(), "load_avg": os.getloadavg()},
                "rows": rows, "table": markdown(rows)}, started)

    print(markdown(rows))


def markdown(rows: list[dict]) -> str:
    """Mean over seeds per number of training users (the seeds' range in brackets)."""
    import numpy as np

    lines = ["| training users | seeds | EMG2Pose active | grasp | rotate | ridge active | "
             "below ridge | training time (s) |", "|---|---|---|---|---|---|---|---|"]
    for n in sorted({r["users"] for r in rows}):
        group = [r for r in rows if r["users"] == n]
        act = [r["emg2pose"]["active"] for r in group]
        net = {k: float(np.mean([r["emg2pose"][k] for r in group]))
               for k in ("active", "grasp", "rotate")}
        ridge = float(np.mean([r["ridge"]["active"] for r in group]))
        spread = f" ({min(act):.3f}-{max(act):.3f})" if len(group) > 1 else ""
        lines.append(f"| {n} | {len(group)} | {net['active']:.3f}{spread} | {net['grasp']:.3f} | "
                     f"{net['rotate']:.3f} | {ridge:.3f} | "
                     f"{100 * (1 - net['active'] / ridge):+.0f} % | "
                     f"{np.mean([r['train_s'] for r in group]):.0f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
