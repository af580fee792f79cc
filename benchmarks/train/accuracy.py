"""Accuracy of the whole chain on the standard synthetic benchmark set (the model targets).

synthesise the benchmark set → retarget every session (labels) → train EMG2Pose for a fixed
wall-clock budget, and the ridge and mean baselines → `dexemg eval` on the held-out session of
each training user and on the held-out user, EMG2Pose in window and streaming mode.
Headline figures and every "below ridge" comparison are on active frames (grasp, rotate,
free; rest excluded); the all-frame MAE is reported beside them, labelled as such.

    .venv/bin/python benchmarks/train/accuracy.py                 # the standard set, 20 min budget
    .venv/bin/python benchmarks/train/accuracy.py --budget 600    # another training budget (s)
    .venv/bin/python benchmarks/train/accuracy.py --quick         # small set, 2 min budget (smoke)
    .venv/bin/python benchmarks/train/accuracy.py --optim lr_patience=0 --variant NAME  # a setting

Prints one table and writes benchmarks/results/train/accuracy.json (or accuracy.quick.json); the
eval reports (report.html …) stay in the work folder. Every number is measured in this run.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402
from benchmarks.common import project_path  # noqa: E402

ROOT = common.ROOT
TARGETS = {"grasp_mae_rad": 0.09, "rotate_mae_rad": 0.15, "below_ridge_fraction": 0.30}
QUICK_SECONDS = 60.0
# quick set: (user, session, role); users 0 and 1 train on sessions 0-1 and are tested on
# session 2 (a new armband placement); user 2 is never seen in training.
QUICK_PLAN = ((0, 0, "train"), (0, 1, "train"), (1, 0, "train"), (1, 1, "train"),
              (0, 2, "heldout_session"), (1, 2, "heldout_session"), (2, 0, "heldout_user"))


def log(msg: str) -> None:
    print(f"[accuracy {time.strftime('%H:%M:%S')}] {msg}", flush=True)


# ----------------------------------------------------------------------------- data


def _quick_set(folder: Path) -> list[dict]:
    """A small set with the benchmark's structure, written by the synthetic operator."""
    from dexemg_cli.session import SessionWriter
    from dexemg_cli.synth import SynthConfig, generate, session_metadata

    entries = []
    for user, session, role in QUICK_PLAN:
        cfg = SynthConfig(user=user, session=session, duration_s=QUICK_SECONDS,
                          protocol=("grasp", "rotate", "free"))
        path = folder / f"u{user}_s{session}.mcap"
        with SessionWriter(path, metadata=session_metadata(cfg), force=True) as w:
            generate(cfg, w)
        entries.append({"path": str(path), "role": role})
    return entries


def _subject(path: Path) -> str:
    from dexemg_cli.session import Session

    s = Session(path)
    try:
        return str((s.metadata or {}).get("subject_id", ""))
    finally:
        s.close()


def _preset_set(folder: Path) -> list[dict]:
    """The standard benchmark preset; roles from its manifest and the subjects trained on."""
    from dexemg_cli.synth import write_benchmark_preset

    manifest = Path(write_benchmark_preset(folder, force=True))
    doc = json.loads(manifest.read_text())
    items = doc["sessions"] if isinstance(doc, dict) and "sessions" in doc else [
        {"path": p if isinstance(p, str) else p["path"], "split": split}
        for split in ("train", "val", "test") for p in doc.get(split, [])]
    entries = []
    for item in items:
        path = (manifest.parent / item["path"]).resolve()
        split = item.get("split") or item.get("role") or ""
        entries.append({"path": str(path), "split": split, "subject": _subject(path)})
    trained = {e["subject"] for e in entries if e["split"] in ("train", "val")}
    for e in entries:
        if e["split"] in ("train", "val", "heldout_session", "heldout_user"):
            e["role"] = "train" if e["split"] == "val" else e["split"]
        else:  # an unnamed test split: held-out user when the subject was never trained on
            e["role"] = "heldout_session" if e["subject"] in trained else "heldout_user"
    return entries


# ----------------------------------------------------------------------------- train + eval


def _train(entries: list[dict], folder: Path, budget_s: float,
           optim: dict | None = None) -> dict:
    """EMG2Pose for the budget, ridge and mean on the train sessions (validation split chosen
    by the training code among them, never the held-out sessions). `optim`: training settings
    other than the defaults (`--optim`)."""
    from dexemg_cli.train.config import TrainConfig
    from dexemg_cli.train.loop import train

    train_paths = [e["labelled"] for e in entries if e["role"] == "train"]
    config = TrainConfig().with_overrides(**(optim or {}), epochs=10_000,
                                          patience=0)  # the budget decides
    ckpts: dict = {}
    timings = {}
    for kind in ("mean", "ridge", "emg2pose"):
        t0 = time.perf_counter()
        result = train(train_paths, folder / f"run_{kind}", config, kind=kind, force=True,
                       device="cpu", time_budget_s=budget_s if kind == "emg2pose" else None)
        timings[kind] = time.perf_counter() - t0
        ckpts[kind] = result.best_path
        val = result.best_val_mae_rad
        log(f"trained {kind} in {timings[kind]:.0f} s, {len(result.history)} epoch(s), "
            f"val MAE {val:.4f} rad" if val is not None else f"trained {kind}")
    ckpts["_timings"] = timings
    return ckpts


def _eval(ckpts: dict, sessions: list[str], mode: str, report_dir: Path):
    from dexemg_cli.evaluate import runner

    models = [ckpts["emg2pose"]] + ([ckpts["ridge"], ckpts["mean"]] if mode == "window" else [])
    ev = runner.evaluate(models, sessions, mode=mode)
    runner.write_report(ev, report_dir, force=True)
    return ev.results


def _row(split: str, entry, mode: str) -> dict:
    """One table row from a model's results (`evaluate.results.ModelResult`)."""
    m, speed = entry.metrics, entry.speed
    task = m.get("per_task", {})
    dist = m.get("distance", {})
    return {
        "split": split, "model": entry.kind, "mode": mode,
        "active_mae_rad": m.get("active", {}).get("mae_rad"),
        "all_frames_mae_rad": m["mae_rad"], "mae_deg": m["mae_deg"],
        "grasp_mae_rad": task.get("grasp", {}).get("mae_rad"),
        "rotate_mae_rad": task.get("rotate", {}).get("mae_rad"),
        "free_mae_rad": task.get("free", {}).get("mae_rad"),
        "fingertip_mm": dist.get("fingertip_mm"),
        "lag_ms": m["lag"]["lag_ms"],
        "jerk_ratio": m["smoothness"]["jerk_ratio"],
        "eval_x_realtime": speed.x_realtime,
        "inference_x_realtime": speed.inference_x_realtime,
        "metrics_x_realtime": speed.data_s / max(speed.eval_s - speed.inference_s, 1e-9),
        "frames": m["frames"],
    }


def _fmt(v, digits=3) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "–"
    return f"{v:.{digits}f}"


def _table(rows: list[dict]) -> str:
    head = ("split", "model", "mode", "active", "all frm", "grasp", "rotate", "free",
            "tip mm", "lag ms", "jerk×", "eval ×RT")
    lines = [" | ".join(f"{h:>9}" for h in head)]
    lines.append("-" * len(lines[0]))
    for r in rows:
        cells = (r["split"], r["model"], r["mode"], _fmt(r["active_mae_rad"]),
                 _fmt(r["all_frames_mae_rad"]),
                 _fmt(r["grasp_mae_rad"]), _fmt(r["rotate_mae_rad"]), _fmt(r["free_mae_rad"]),
                 _fmt(r["fingertip_mm"], 1), _fmt(r["lag_ms"], 0), _fmt(r["jerk_ratio"], 2),
                 _fmt(r["eval_x_realtime"], 0))
        lines.append(" | ".join(f"{c:>9}" for c in cells))
    return "\n".join(lines)


def _targets(rows: list[dict]) -> list[dict]:
    """The model targets, EMG2Pose window mode vs ridge, on the held-out session and user;
    active frames only."""
    out = []
    for split in ("heldout_session", "heldout_user"):
        def find(model, mode="window", split=split):
            return next((r for r in rows if r["split"] == split and r["model"] == model
                         and r["mode"] == mode), None)

        net, ridge = find("emg2pose"), find("ridge")
        if net is None:
            continue
        for key, label in (("grasp_mae_rad", "grasp MAE ≤ 0.09 rad"),
                           ("rotate_mae_rad", "in-hand rotation MAE ≤ 0.15 rad")):
            v = net[key]
            out.append({"split": split, "target": label, "value": v,
                        "met": v is not None and v <= TARGETS[key]})
        if ridge is None:
            continue
        for key, name in (("active_mae_rad", "active frames"), ("grasp_mae_rad", "grasp"),
                          ("rotate_mae_rad", "rotation")):
            if net[key] is not None and ridge[key]:
                b = 1.0 - net[key] / ridge[key]
                out.append({"split": split, "target": f"≥ 30 % below ridge ({name})",
                            "value": b, "met": b >= TARGETS["below_ridge_fraction"]})
    return out


def _setting(text: str) -> tuple[str, object]:
    """KEY=VALUE of --optim, the value read as TOML (numbers, booleans, strings)."""
    import tomllib

    key, eq, value = text.partition("=")
    if not eq or not key.strip():
        raise SystemExit(f"--optim {text!r}: expected KEY=VALUE, e.g. lr_patience=0")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value.strip()
    return key.strip(), parsed


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, f"small set ({len(QUICK_PLAN)} × {QUICK_SECONDS:.0f} s), "
                                "2 min budget")
    ap.add_argument("--budget", type=float, default=None,
                    help="EMG2Pose training budget in seconds (default 1200, quick 120)")
    ap.add_argument("--workers", type=int, default=2, help="retargeting processes (default 2)")
    ap.add_argument("--optim", action="append", default=[], metavar="KEY=VALUE",
                    help="an EMG2Pose training setting other than the default ([optim] of "
                         "train.toml, e.g. lr_patience=0: no learning-rate halving); repeatable")
    ap.add_argument("--work", type=Path, default=None,
                    help="work folder (default: a temporary folder, kept and printed)")
    args = common.parse(ap)
    optim = dict(_setting(kv) for kv in args.optim)
    budget = args.budget if args.budget is not None else (120.0 if args.quick else 1200.0)
    work = args.work or Path(tempfile.mkdtemp(prefix="dexemg_accuracy_"))
    work.mkdir(parents=True, exist_ok=True)
    data_dir = work / "data"
    if data_dir.exists():
        shutil.rmtree(data_dir)
    data_dir.mkdir()
    t_all = time.perf_counter()

    log(f"work folder {work}; synthesising the {'quick' if args.quick else 'benchmark'} set")
    t0 = time.perf_counter()
    entries = _quick_set(data_dir) if args.quick else _preset_set(data_dir)
    synth_s = time.perf_counter() - t0
    log(f"{len(entries)} sessions in {synth_s:.0f} s; retargeting")
    retarget_s = common.label_sessions(entries, data_dir, workers=args.workers)
    log(f"retargeted in {retarget_s:.0f} s; training (EMG2Pose budget {budget:.0f} s)")
    ckpts = _train(entries, work, budget, optim)
    timings = ckpts.pop("_timings")

    rows, reports = [], {}
    for split in ("heldout_session", "heldout_user"):
        sessions = [e["labelled"] for e in entries if e["role"] == split]
        if not sessions:
            continue
        for mode in ("window", "stream"):
            rdir = work / f"report_{split}_{mode}"
            log(f"eval {split} ({len(sessions)} session(s)), {mode} mode")
            res = _eval(ckpts, sessions, mode, rdir)
            reports[f"{split}_{mode}"] = str(rdir / "report.html")
            for entry in res.models:
                rows.append(_row(split, entry, mode))
    table = _table(rows)
    targets = _targets(rows)
    print()
    print(table)
    print()
    metric_speed = min(r["metrics_x_realtime"] for r in rows) if rows else float("nan")
    print(f"  eval ×RT = session time / (inference + metrics); the metrics alone run at "
          f"≥ {metric_speed:.0f}× real time in every row")
    for t in targets:
        print(f"  {'PASS' if t['met'] else 'MISS'}  {t['split']}: {t['target']}: "
              f"{_fmt(t['value'])}")
    for name, path in reports.items():
        print(f"  report {name}: {path}")
    result = {
        "benchmark": "accuracy", "quick": args.quick, "budget_s": budget, "optim": optim,
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                    "python": platform.python_version()},
        "sessions": [{k: project_path(v) if k == "path" else v for k, v in e.items()
                      if k in ("path", "role", "subject", "split")} for e in entries],
        "timings_s": {"synthesise": synth_s, "retarget": retarget_s,
                      **{f"train_{k}": v for k, v in timings.items()},
                      "total": time.perf_counter() - t_all},
        "rows": rows, "targets": targets, "table": table,
        "reports": {k: project_path(v) for k, v in reports.items()},
    }
    from dexemg_cli.evaluate.report import json_safe

    common.write_results(common.results_path(__file__, variant=common.default_variant(args)),
                         json_safe(result), started)



if __name__ == "__main__":
    main()
