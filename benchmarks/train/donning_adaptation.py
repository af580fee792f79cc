"""Does the EMG-only donning step (`dexemg calibrate --emg-only`) help on the accuracy
benchmark's held-out sessions and user? Each test session's first minute of EMG (no labels)
re-fits the models' normalisation, and for EMG2Pose also the armband rotation; the whole
session is then decoded. Ridge gets the same re-fitted normalisation (it has no rotation
step), so both decoders see the same adaptation data.

Reads the models and sessions an accuracy run left in its work folder:

    .venv/bin/python benchmarks/train/accuracy.py --budget 300 --work runs/accuracy
    .venv/bin/python benchmarks/train/donning_adaptation.py --work runs/accuracy

Writes benchmarks/results/train/donning_adaptation.json and prints a Markdown table (active-frame
MAE in rad, pooled over each split's sessions; window mode).
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402
from benchmarks.common import project_path  # noqa: E402

ROOT = common.ROOT
KEYS = ("active", "grasp", "rotate", "free")


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "the first 20 s of EMG per session")
    ap.add_argument("--work", type=Path, default=ROOT / "runs" / "accuracy")
    ap.add_argument("--minutes", type=float, default=1.0, help="unlabelled EMG per session")
    args = common.parse(ap, {"minutes": 1 / 3})
    from model_study import active_row

    from dexemg_cli.model import load_checkpoint
    from dexemg_cli.model.checkpoint import save_checkpoint
    from dexemg_cli.train.calibrate import adapt_donning, read_emg

    # the sessions of the accuracy benchmark's run in --work (same area, same results folder)
    run = json.loads(common.results_path(__file__, "accuracy").read_text())
    splits: dict[str, list[str]] = {}
    for s in run["sessions"]:
        if s["role"] != "train":
            labelled = args.work / "data" / f"{Path(s['path']).stem}.labelled.mcap"
            splits.setdefault(s["role"], []).append(str(labelled))
    models = {k: load_checkpoint(args.work / f"run_{k}" / "best.pt") for k in ("emg2pose", "ridge")}
    rows = []
    with tempfile.TemporaryDirectory(prefix="dexemg-donning-") as tmp:
        for split, sessions in splits.items():
            for step in ("none", "normalisation", "normalisation + rotation"):
                per_model: dict[str, list[dict]] = {k: [] for k in models}
                weights = []
                rotations = []
                for path in sessions:
                    emg, rate = read_emg([path])
                    first = emg[: int(args.minutes * 60 * rate)]
                    ckpts = {}
                    for kind, ckpt in models.items():
                        if step == "none":
                            ckpts[kind] = args.work / f"run_{kind}" / "best.pt"
                            continue
                        adapted, fit = adapt_donning(ckpt, first,
                                                     rotation=step.endswith("rotation"))
                        if kind == "emg2pose":
                            rotations.append(fit.rotation_channels)
                        ckpts[kind] = save_checkpoint(adapted, Path(tmp) / f"{kind}.pt",
                                                      force=True)
                    figures = active_row(ckpts, [path])
                    for kind in models:
                        per_model[kind].append(figures[kind])
                    weights.append(emg.shape[0])
                for kind, cells in per_model.items():
                    rows.append({"split": split, "model": kind, "adaptation": step,
                                 "rotation_channels": rotations if kind == "emg2pose" else None,
                                 **{k: float(np.average([c[k] for c in cells], weights=weights))
                                    for k in KEYS}})
                print(split, step, {r["model"]: round(r["active"], 3) for r in rows[-2:]},
                      flush=True)
    table = ["| split | adaptation (first minute of EMG) | EMG2Pose active | grasp | rotate | "
             "ridge active | below ridge |", "|---|---|---|---|---|---|---|"]
    for split in splits:
        for step in ("none", "normalisation", "normalisation + rotation"):
            net, rid = (next(r for r in rows if r["split"] == split and r["model"] == m
                             and r["adaptation"] == step) for m in models)
            table.append(f"| {split} | {step} | {net['active']:.3f} | {net['grasp']:.3f} | "
                         f"{net['rotate']:.3f} | {rid['active']:.3f} | "
                         f"{100 * (1 - net['active'] / rid['active']):+.0f} % |")
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)), {
        "benchmark": "donning_adaptation", "work": project_path(args.work), "minutes": args.minutes,
        "rows": rows, "table": "\n".join(table)}, started)

    print("\n".join(table))


if __name__ == "__main__":
    main()
