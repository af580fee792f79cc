"""New-user calibration curve: held-out-user active-frame MAE against minutes of labelled
calibration data, fine-tuned from a trained checkpoint, beside training from scratch and ridge
on the same minutes; and the new-donning adaptation from EMG alone (0 labelled minutes).

The new user is synthetic user 2 (never in the base model's training): a calibration
recording (session 1) of up to the largest --minutes, and a test session (session 0, another
donning) that no model trains on. The EMG-only adaptation reads the test session's own
unlabelled EMG (what a wearer would record right after putting the armband on).

    .venv/bin/python benchmarks/train/calibration.py --base runs/model_study/A_default_seed0/best.pt
    .venv/bin/python benchmarks/train/calibration.py --base CKPT --minutes 0.5,1,2,5 --epochs 10
    .venv/bin/python benchmarks/train/calibration.py --ridge-only   # refit the ridge rows alone

Writes benchmarks/results/train/calibration.json and prints a Markdown table.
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


TEST: list[str] = []  # the test session, set by main


def log(msg: str) -> None:
    print(f"[calibration {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def _session(folder: Path, user: int, session: int, seconds: float) -> str:
    from model_study import make_data

    e = make_data(folder, seconds, 1, [("A", user, session, "calibration")])[0]
    return e["labelled"]


def _active(ckpt: Path, test: str) -> dict:
    from model_study import active_row

    return active_row({"m": ckpt}, [test])["m"]


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "0.5 and 1 labelled minutes, 1 epoch of 64 windows")
    ap.add_argument("--base", type=Path, help="checkpoint trained on users 0, 1 (required "
                                              "unless --ridge-only; --quick: the shipped "
                                              "sample model)")
    ap.add_argument("--minutes", default="0.5,1,2,5")
    ap.add_argument("--epochs", type=int, default=6)
    ap.add_argument("--windows-per-epoch", type=int, default=256)
    ap.add_argument("--user", type=int, default=2)
    ap.add_argument("--data", type=Path, default=ROOT / "runs" / "model_study")
    ap.add_argument("--ridge-only", action="store_true",
                    help="fit only the ridge rows again (current defaults) into the stored "
                         "results; the earlier figures are kept under ridge_before")
    args = common.parse(ap, {"minutes": "0.5,1", "epochs": 1, "windows_per_epoch": 64})
    args.started = started
    args.out = common.results_path(__file__, variant=common.default_variant(args))
    if args.base is None and args.quick:
        args.base = ROOT / "sample_data" / "emg2pose-synthetic.pt"
    if args.base is None and not args.ridge_only:
        ap.error("--base is required (or --ridge-only)")

    import torch

    torch.set_num_threads(1)
    from dexemg_cli.model import load_checkpoint
    from dexemg_cli.model.checkpoint import save_checkpoint
    from dexemg_cli.train.calibrate import adapt_donning, read_emg
    from dexemg_cli.train.config import config_from_dict
    from dexemg_cli.train.loop import train

    minutes = [float(m) for m in args.minutes.split(",")]
    t_all = time.perf_counter()
    test = _session(args.data, args.user, 0, 60.0)
    TEST[:] = [test]
    calib = _session(args.data, args.user, 1, 60.0 * max(minutes) + 5.0)
    if args.ridge_only:
        refit_ridge_rows(calib, test, minutes, args.data, args)
        return
    base = load_checkpoint(args.base)
    rows = [{"minutes": 0.0, "model": "base (no calibration)", **_active(args.base, test)}]
    emg, _ = read_emg([test])
    donned, fit = adapt_donning(base, emg)
    don_path = save_checkpoint(donned, args.data / "cal_donning.pt", force=True)
    rows.append({"minutes": 0.0, "model": "base + donning (EMG only)",
                 "rotation_channels": fit.rotation_channels, **_active(don_path, test)})
    log(f"0 min: base {rows[0]['active']:.3f}, donning {rows[1]['active']:.3f} "
        f"(rotation {fit.rotation_channels:+.1f})")
    optim = {"epochs": args.epochs, "patience": 0, "threads": 1,
             "windows_per_epoch": args.windows_per_epoch}
    for m in minutes:
        limit = 60.0 * m
        for name, kind, init, lr in (("fine-tuned", "emg2pose", base, 3e-4),
                                     ("from scratch", "emg2pose", None, 1e-3),
                                     ("ridge", "ridge", None, 1e-3)):
            cfg = config_from_dict({"optim": {**optim, "lr": lr}})
            t0 = time.perf_counter()
            result = train([calib], args.data / f"cal_{name.replace(' ', '_')}_{m:g}min", cfg,
                           kind, force=True, device="cpu", init=init, limit_s=limit)
            row = {"minutes": m, "model": name, "train_s": time.perf_counter() - t0,
                   **_active(result.best_path, test)}
            rows.append(row)
            log(f"{m:g} min {name}: active {row['active']:.3f} in {row['train_s']:.0f} s")
            if name == "fine-tuned":  # and then the donning step on the test session's EMG
                rows.append(donning_row(result.best_path, emg, args.data, m))
            _write(rows, args, t_all)
    print(_markdown(rows))


def refit_ridge_rows(calib: str, test: str, minutes: list[float], folder: Path, args) -> None:
    from dexemg_cli.train.config import config_from_dict
    from dexemg_cli.train.loop import train

    out = args.out
    doc = json.loads(out.read_text())
    for m in minutes:
        result = train([calib], folder / f"cal_ridge_{m:g}min", config_from_dict({}), "ridge",
                       force=True, limit_s=60.0 * m)
        figures = _active(result.best_path, test)
        log(f"{m:g} min ridge: active {figures['active']:.3f}")
        for row in doc["rows"]:
            if row["model"] == "ridge" and row["minutes"] == m:
                row.setdefault("ridge_before", {k: row[k] for k in figures})
                row.update(figures)
    doc["table"] = _markdown(doc["rows"])
    common.write_results(out, doc, args.started)
    print(doc["table"])


def donning_row(ckpt_path: Path, emg, folder: Path, minutes: float) -> dict:
    """A calibrated checkpoint adapted to the test donning from its unlabelled EMG."""
    from dexemg_cli.model import load_checkpoint
    from dexemg_cli.model.checkpoint import save_checkpoint
    from dexemg_cli.train.calibrate import adapt_donning

    adapted, fit = adapt_donning(load_checkpoint(ckpt_path), emg)
    path = save_checkpoint(adapted, folder / f"cal_ft_donning_{minutes:g}min.pt", force=True)
    return {"minutes": minutes, "model": "fine-tuned + donning",
            "rotation_channels": fit.rotation_channels, **_active(path, TEST[0])}


def _markdown(rows: list[dict]) -> str:
    lines = ["| labelled minutes | model | active | grasp | rotate | free |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['minutes']:g} | {r['model']} | " + " | ".join(
            f"{r[k]:.3f}" if r.get(k) is not None else "–"
            for k in ("active", "grasp", "rotate", "free")) + " |")
    return "\n".join(lines)


def _write(rows: list[dict], args, t_all: float) -> None:
    common.write_results(args.out, {
        "benchmark": "calibration", "base": common.project_path(args.base), "user": args.user,
        "epochs": args.epochs, "windows_per_epoch": args.windows_per_epoch,
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                    "load_avg": os.getloadavg()},
        "rows": rows, "table": _markdown(rows), "total_s": time.perf_counter() - t_all,
    }, args.started)



if __name__ == "__main__":
    main()
