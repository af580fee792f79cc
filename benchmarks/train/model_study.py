"""Which EMG2Pose settings decode best on data they were not tuned to: a one-factor-at-a-time
study around the defaults, at equal training time, with the ridge baseline on the same data.

Data (synthetic operator, retargeted): configuration A trains on users 0 and 1 (sessions 0
and 1) and tests on session 2 of both (held-out session: new armband placement) and on user 2
(held-out user); fresh users 7 and 8 (never used by the preset or any tuning) confirm the
choice. Configuration B has other physiology (population seed 1: other anatomy and
crosstalk; electromechanical delay 120 ms instead of 40-90; glove noise 6 mm; armband
rotated 60°) and is trained and tested the same way.

Every figure is active-frame MAE (grasp, rotate, free; rest excluded), window mode. Each run
keeps the checkpoint of its best validation epoch; the table names that epoch and also scores
the last epoch, so a variant's figure can be told from the epoch its validation happened to
keep.

    .venv/bin/python benchmarks/train/model_study.py                       # all variants, 1 seed
    .venv/bin/python benchmarks/train/model_study.py --seeds 3 --budget 600
    .venv/bin/python benchmarks/train/model_study.py --variants default,wide --data /tmp/study
    .venv/bin/python benchmarks/train/model_study.py --epochs 40 --append --configs B \
        --b-variants default --seeds 2 --first-seed 1      # add seeds 1-2 of B's default
    .venv/bin/python benchmarks/train/model_study.py --epochs 40 --refit-ridge
        # the ridge alone, refitted with today's defaults, in every stored row
    .venv/bin/python benchmarks/train/model_study.py --epochs 40 --last-epoch
        # each stored run's last-epoch checkpoint scored beside its best-validation one

Writes benchmarks/results/train/model_study.json and prints one table (a Markdown table, as pasted
into docs/model.md).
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

# (config, user, session, role)
PLAN_A = [("A", u, s, "train") for u in (0, 1) for s in (0, 1)] + [
    ("A", 0, 2, "heldout_session"), ("A", 1, 2, "heldout_session"), ("A", 2, 0, "heldout_user"),
    ("A", 7, 0, "fresh_user"), ("A", 8, 0, "fresh_user")]
PLAN_B = [("B", u, s, "train") for u in (0, 1) for s in (0, 1)] + [
    ("B", 0, 2, "heldout_session"), ("B", 1, 2, "heldout_session"), ("B", 2, 0, "heldout_user"),
    ("B", 7, 0, "fresh_user"), ("B", 8, 0, "fresh_user")]
PHYSIOLOGY_B = {"population_seed": 1, "electromechanical_delay_s": 0.12,
                "keypoint_noise_m": 0.006, "armband_rotation_deg": 60.0}

# The study varies one factor at a time around the defaults it started from (a 400-sample
# window, before the study made 200 the default), pinned so a rerun measures the same runs.
STUDY_BASE_MODEL = {"window_samples": 400}

VARIANTS: dict[str, dict] = {
    "default": {},
    "window_200": {"model": {"window_samples": 200}},
    "window_800": {"model": {"window_samples": 800}},
    "narrow_lstm64": {"model": {"lstm_hidden": 64, "mlp_hidden": 64}},
    "wide_lstm256": {"model": {"lstm_hidden": 256, "mlp_hidden": 256}},
    "deep_lstm3": {"model": {"lstm_layers": 3}},
    "no_augment": {"augment": {"rotation_channels": 0.0, "amplitude_log_std": 0.0,
                               "noise_std": 0.0, "time_shift_samples": 0}},
    "no_rotation_aug": {"augment": {"rotation_channels": 0.0}},
    "strong_augment": {"augment": {"rotation_channels": 1.5, "amplitude_log_std": 0.2,
                                   "noise_std": 0.1, "time_shift_samples": 10}},
    "fingertip_10": {"optim": {"fingertip_weight": 10.0}},
    "lr_3e-3": {"optim": {"lr": 3e-3}},
    "no_plateau": {"optim": {"lr_patience": 0}},
    "lr_patience_20": {"optim": {"lr_patience": 20}},
    "double_time": {"_budget_factor": 2.0},  # twice the budget (or the epochs)
}


def log(msg: str) -> None:
    print(f"[study {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def _written_by(path: Path) -> dict | None:
    """The synthetic config a session file was generated with (None if it names none)."""
    from dexemg_cli.session import Session

    s = Session(path)
    try:
        return ((s.metadata or {}).get("synthetic") or {}).get("config")
    finally:
        s.close()


def make_data(folder: Path, seconds: float, workers: int, plans: list) -> list[dict]:
    """Synthesise and retarget every planned session, skipping those already there from the
    same config (physiology included), so a folder from another world is never reused."""

    from dexemg_cli.session import SessionWriter
    from dexemg_cli.synth import SynthConfig, generate, session_metadata

    folder.mkdir(parents=True, exist_ok=True)
    entries, todo = [], []
    for cfg_name, user, session, role in plans:
        extra = PHYSIOLOGY_B if cfg_name == "B" else {}
        raw = folder / f"{cfg_name}_u{user}_s{session}.mcap"
        labelled = folder / f"{raw.stem}.labelled.mcap"
        e = {"config": cfg_name, "user": user, "session": session, "role": role,
             "path": str(raw), "labelled": str(labelled)}
        entries.append(e)
        cfg = SynthConfig(user=user, session=session, duration_s=seconds,
                          protocol=("grasp", "rotate", "free"), **extra)
        if labelled.is_file() and _written_by(labelled) == cfg.to_dict():
            continue
        with SessionWriter(raw, metadata=session_metadata(cfg), force=True) as w:
            generate(cfg, w)
        todo.append(e)
    if todo:
        log(f"retargeting {len(todo)} session(s)")
        common.label_sessions(todo, folder, workers)
    return entries


def sessions_of(entries: list[dict], cfg_name: str, role: str) -> list[str]:
    """The labelled sessions of one configuration and role (train or a test split)."""
    return [e["labelled"] for e in entries if e["config"] == cfg_name and e["role"] == role]


def run_folder(work: Path, cfg_name: str, variant: str, seed: int, epochs: int) -> Path:
    """Where one run trains (an epoch-count run is named by its epochs)."""
    return work / (f"{cfg_name}_{variant}_seed{seed}" + (f"_e{epochs}" if epochs else ""))


def train_config(overrides: dict, seed: int, epochs: int = 10_000):
    from dexemg_cli.train.config import config_from_dict

    raw = {"model": dict(STUDY_BASE_MODEL)}
    for k, v in overrides.items():
        if not k.startswith("_"):
            raw.setdefault(k, {}).update(v)
    raw.setdefault("optim", {}).update({"seed": seed, "epochs": epochs, "patience": 0,
                                        "threads": 1})
    return config_from_dict(raw)


def active_row(ckpts: dict[str, Path], sessions: list[str]) -> dict:
    """Active-frame, grasp, rotate and free MAE of each model on the sessions."""
    from dexemg_cli.evaluate import runner

    names = list(ckpts)
    ev = runner.evaluate([ckpts[n] for n in names], sessions, distances=False)
    out = {}
    for name, entry in zip(names, ev.results.models, strict=True):
        m = entry.metrics
        tasks = m["per_task"]
        out[name] = {"active": m["active"]["mae_rad"],
                     "grasp": tasks.get("grasp", {}).get("mae_rad"),
                     "rotate": tasks.get("rotate", {}).get("mae_rad"),
                     "free": tasks.get("free", {}).get("mae_rad"),
                     "all_frames": m["mae_rad"]}
    return out


def run_variant(name: str, seed: int, entries: list[dict], cfg_name: str, budget_s: float,
                work: Path, ridge: Path, epochs: int = 0) -> dict:
    """Train one variant: for `epochs` epochs when given (load-independent), else for the
    wall-clock budget."""
    from dexemg_cli.train.loop import train

    over = VARIANTS[name]
    factor = float(over.get("_budget_factor", 1.0))
    budget = None if epochs else budget_s * factor
    train_paths = sessions_of(entries, cfg_name, "train")
    t0 = time.perf_counter()
    folder = run_folder(work, cfg_name, name, seed, epochs)
    result = train(train_paths, folder, train_config(over, seed, int(epochs * factor) or 10_000),
                   force=True, device="cpu", time_budget_s=budget)
    train_s = time.perf_counter() - t0
    from dexemg_cli.model import load_checkpoint

    row = {"variant": name, "seed": seed, "config": cfg_name, "budget_s": budget,
           "train_s": train_s, "epochs": len(result.history),
           "best_epoch": load_checkpoint(result.best_path).info.epoch,
           "parameters": result.describe.get("parameters"), "splits": {}}
    for split in ("heldout_session", "heldout_user", "fresh_user"):
        sessions = sessions_of(entries, cfg_name, split)
        if sessions:
            row["splits"][split] = active_row({"emg2pose": result.best_path,
                                               "emg2pose_last": result.last_path,
                                               "ridge": ridge}, sessions)
    log(f"{cfg_name} {name} seed {seed}: {row['epochs']} epochs in {train_s:.0f} s; " + ", ".join(
        f"{s} {r['emg2pose']['active']:.3f} (ridge {r['ridge']['active']:.3f})"
        for s, r in row["splits"].items()))
    return row


def refit_ridge(out: Path, entries: list[dict], configs: list[str], work: Path,
                started: common.Run) -> None:
    """Ridge on each configuration's training sessions with today's defaults, evaluated on
    every split and written into the stored rows (the networks' figures are untouched)."""
    from dexemg_cli.model import load_checkpoint
    from dexemg_cli.train.loop import train

    doc = json.loads(out.read_text())
    fits = doc.setdefault("ridge_fits", {})
    for cfg_name in configs:
        train_paths = sessions_of(entries, cfg_name, "train")
        ridge = train(train_paths, work / f"{cfg_name}_ridge", train_config({}, 0), "ridge",
                      force=True).best_path
        baseline = load_checkpoint(ridge).baseline
        fits[cfg_name] = {"alpha": baseline["alpha"],
                          "folds": baseline.get("alpha_selection", {}).get("folds")}
        for split in ("heldout_session", "heldout_user", "fresh_user"):
            sessions = sessions_of(entries, cfg_name, split)
            figures = active_row({"ridge": ridge}, sessions)["ridge"]
            log(f"{cfg_name} ridge (alpha {baseline['alpha']:g}) {split}: "
                f"{figures['active']:.3f}")
            for row in doc["rows"]:
                if row["config"] == cfg_name and split in row["splits"]:
                    cell = row["splits"][split]
                    cell.setdefault("ridge_before", cell["ridge"])
                    cell["ridge"] = figures
    doc["table"] = markdown(doc["rows"])
    common.write_results(out, doc, started)

    print(doc["table"])
    print(f"\nwrote {out}")


def add_last_epoch(out: Path, entries: list[dict], work: Path, started: common.Run) -> None:
    """Score each stored row's last-epoch checkpoint beside its best-validation one
    (`emg2pose_last`): whether a variant's figure comes from the architecture or from the
    epoch its validation kept. Rows whose run folder is gone are left as they are."""
    doc = json.loads(out.read_text())
    for row in doc["rows"]:
        epochs = 0 if row["budget_s"] is not None else doc.get("epochs") or 0
        last = run_folder(work, row["config"], row["variant"], row["seed"], epochs) / "last.pt"
        if not last.is_file():
            log(f"{row['config']} {row['variant']} seed {row['seed']}: no {last}, skipped")
            continue
        for split, cell in row["splits"].items():
            sessions = sessions_of(entries, row["config"], split)
            cell["emg2pose_last"] = active_row({"emg2pose_last": last}, sessions)["emg2pose_last"]
        log(f"{row['config']} {row['variant']} seed {row['seed']} (best epoch "
            f"{row['best_epoch']} of {row['epochs']}), last epoch: " + ", ".join(
                f"{s} {c['emg2pose_last']['active']:.3f}" for s, c in row["splits"].items()))
    doc["table"] = markdown(doc["rows"])
    common.write_results(out, doc, started)
    print(doc["table"])


def merge_rows(rows: list[dict], new: list[dict]) -> list[dict]:
    """Rows with `new` added; a new row replaces an old one of the same configuration, variant
    and seed (so a study can be rerun or extended a few runs at a time)."""
    def key(r: dict) -> tuple:
        return r["config"], r["variant"], r["seed"]

    replaced = {key(r) for r in new}
    return [r for r in rows if key(r) not in replaced] + new


def _below(net: float | None, ridge: float | None) -> str:
    if net is None or not ridge:
        return "–"
    return f"{100 * (1 - net / ridge):+.0f} %"


def markdown(rows: list[dict]) -> str:
    """One table: per variant and configuration, mean over seeds, with the ridge reduction."""
    import numpy as np

    head = ("config", "variant", "seeds", "params", "epochs", "best epoch", "split", "active",
            "active, seeds' range", "grasp", "rotate", "free",
            "below ridge, + = better (active / grasp / rotate)", "last epoch: active")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    keys = sorted({(r["config"], r["variant"]) for r in rows},
                  key=lambda k: (k[0], list(VARIANTS).index(k[1])))
    for cfg_name, variant in keys:
        group = [r for r in rows if r["config"] == cfg_name and r["variant"] == variant]
        for split in ("heldout_session", "heldout_user", "fresh_user"):
            cells = [r["splits"][split] for r in group if split in r["splits"]]
            if not cells:
                continue

            def mean(model, key, cells=cells):
                v = [c[model][key] for c in cells if c[model][key] is not None]
                return float(np.mean(v)) if v else None

            net = {k: mean("emg2pose", k) for k in ("active", "grasp", "rotate", "free")}
            rid = {k: mean("ridge", k) for k in ("active", "grasp", "rotate")}
            act = [c["emg2pose"]["active"] for c in cells]
            last = [c["emg2pose_last"]["active"] for c in cells if "emg2pose_last" in c]
            lines.append("| " + " | ".join([
                cfg_name, variant, str(len(group)), f"{group[0]['parameters'] or 0:,}",
                f"{np.mean([r['epochs'] for r in group]):.0f}",
                ", ".join(str(r.get("best_epoch", "–")) for r in group), split,
                f"{net['active']:.3f}", f"{min(act):.3f}-{max(act):.3f}",
                *(f"{net[k]:.3f}" if net[k] is not None else "–"
                  for k in ("grasp", "rotate", "free")),
                " / ".join(_below(net[k], rid[k]) for k in ("active", "grasp", "rotate")),
                f"{np.mean(last):.3f}" if len(last) == len(cells) else "–",
            ]) + " |")
    return "\n".join(lines)


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "configuration A, the default variant, 20 s sessions, 20 s "
                                "training")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--budget", type=float, default=120.0, help="training seconds per run")
    ap.add_argument("--epochs", type=int, default=0,
                    help="train every variant for this many epochs instead of --budget")
    ap.add_argument("--seconds", type=float, default=60.0, help="seconds per session")
    ap.add_argument("--configs", default="A,B", help="A (benchmark physiology), B (other)")
    ap.add_argument("--b-variants", default="default",
                    help="variants also run on configuration B (default: the defaults)")
    ap.add_argument("--data", type=Path, default=ROOT / "runs" / "model_study")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--refit-ridge", action="store_true",
                    help="fit only the ridge baseline again (current defaults) and put its "
                         "figures in every stored row; the earlier ridge figures are kept "
                         "under ridge_before")
    ap.add_argument("--last-epoch", action="store_true",
                    help="score the stored rows' last-epoch checkpoints (from their run "
                         "folders under --data) beside the best-validation ones; no training")
    ap.add_argument("--append", action="store_true",
                    help="merge into the rows already in the results file (a rerun replaces the "
                         "row of the same config, variant and seed)")
    args = common.parse(ap, {"variants": "default", "configs": "A", "seconds": 20.0,
                             "budget": 20.0})
    import torch

    torch.set_num_threads(1)
    from dexemg_cli.train.loop import train

    configs = args.configs.split(",")
    plans = (PLAN_A if "A" in configs else []) + (PLAN_B if "B" in configs else [])
    t_all = time.perf_counter()
    entries = make_data(args.data, args.seconds, args.workers, plans)
    out = common.results_path(__file__, variant=args.variant or (
        "quick" if args.quick else None if args.epochs else "budget"))
    if args.refit_ridge:
        refit_ridge(out, entries, configs, args.data, started)
        return
    if args.last_epoch:
        add_last_epoch(out, entries, args.data, started)
        return
    rows = json.loads(out.read_text())["rows"] if args.append and out.is_file() else []
    for cfg_name in configs:
        train_paths = sessions_of(entries, cfg_name, "train")
        ridge = train(train_paths, args.data / f"{cfg_name}_ridge", train_config({}, 0),
                      "ridge", force=True).best_path
        names = args.variants.split(",") if cfg_name == "A" else args.b_variants.split(",")
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            for name in names:
                rows = merge_rows(rows, [run_variant(name, seed, entries, cfg_name,
                                                     args.budget, args.data, ridge,
                                                     args.epochs)])
                common.write_results(out, {
                    "benchmark": "model_study", "budget_s": None if args.epochs else args.budget,
                    "epochs": args.epochs or None, "seeds": sorted({r["seed"] for r in rows}),
                    "session_s": args.seconds, "physiology_b": PHYSIOLOGY_B,
                    "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                                "load_avg": os.getloadavg()},
                    "rows": rows, "table": markdown(rows),
                    "total_s": time.perf_counter() - t_all}, started)
    print(markdown(rows))



if __name__ == "__main__":
    main()
