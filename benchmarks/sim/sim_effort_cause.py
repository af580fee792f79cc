"""Why the decoded grip effort adds nothing on a model: its level, its effect, and the noise floor.

Three parts, cheapest first (each `--part`, default all):

1. table: the stored grasp tables (`--tables`, default the two retrained-model runs): the
   `emg-closed` and `emg-closed+effort` rows run the same trials (same EMG draw, same
   placement), so they are compared pairwise — per category, the trials only one of them
   placed, with the exact McNemar (sign) test — and the decoded effort and the closure it
   added while the object was held.
2. head: the model's decoded effort against the synthetic operator's grip-effort label on a
   held-out user's session it never saw (`--user`, default 3, session 0, the benchmark
   protocol, `--head-s` s): overall and per task (grasp, rotate, free) MAE, Pearson r, mean
   label and mean decoded value, and the slope of decoded on labelled effort (1: the head
   follows the grip at the right scale; near 0: flat).
3. loop: a few closed-loop trials of chosen cells (`--cells`, `--trials`), each run as
   `emg-closed` and as `emg-closed+effort` at several mapping gains (`--gains`, rad per unit
   of effort; the default mapping is 1): the teleop log of each trial gives, per tick, the
   decoded effort, the closure added and the fingers the mapping took as in contact, summarised
   over the first attempt's grasp, hold (lift, transport) and the rest. A gain so small that
   the closure stays under a milliradian (0.02) measures the noise floor: how many trials flip
   outcome for a change of the command that cannot matter physically.

    nice -n 10 .venv/bin/python benchmarks/sim/sim_effort_cause.py --trials 6
    nice -n 10 .venv/bin/python benchmarks/sim/sim_effort_cause.py --quick     # 2 trials, 2 cells

Writes benchmarks/results/sim/sim_effort_cause.json (.quick.json with --quick). Ground truth
(the effort label, the operator's reactions) is read here only to explain; teleop never sees it.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402
from dexemg_cli.sim.stats import sign_test_p  # noqa: E402

SAMPLE_MODEL = common.ROOT / "sample_data" / "emg2pose-synthetic.pt"
TABLES = ("benchmarks/results/sim/sim_bench.retrained.json",
          "benchmarks/results/sim/sim_bench.retrained_wrap.json")
CELLS = "trained:deformable,unseen:cylinder,trained:cylinder,trained:tiny"
MAPPINGS = "0.02/all,1/all,3/all,1/distal"
HOLD_PHASES = ("lift", "transport")


def log(msg: str) -> None:
    print(f"[sim_effort_cause {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def paired(trials: list[dict], a: str, b: str, key: str = "success") -> dict:
    """Per category (and overall): both, only a, only b, neither; and the sign-test p."""
    by_trial: dict[tuple, dict[str, dict]] = {}
    for t in trials:
        k = (t["condition"], t["category"], t["object_name"], t["trial"])
        by_trial.setdefault(k, {})[t["controller"]] = t
    out: dict[str, dict] = {}
    for k, rows in by_trial.items():
        if a not in rows or b not in rows:
            continue
        for cell in (k[1], "overall"):
            c = out.setdefault(cell, {"both": 0, f"only_{a}": 0, f"only_{b}": 0, "neither": 0,
                                      "hold_effort": [], "hold_closure_rad": []})
            ra, rb = bool(rows[a][key]), bool(rows[b][key])
            c["both" if ra and rb else f"only_{a}" if ra else f"only_{b}" if rb
              else "neither"] += 1
            for name, field in (("hold_effort", "hold_effort"),
                                ("hold_closure_rad", "hold_effort_closure_rad")):
                v = rows[b].get(field)
                if v is not None and np.isfinite(v):
                    c[name].append(float(v))
    for c in out.values():
        c["sign_test_p"] = sign_test_p(c[f"only_{a}"], c[f"only_{b}"])
        for name in ("hold_effort", "hold_closure_rad"):
            v = c.pop(name)
            c[f"{name}_mean"] = float(np.mean(v)) if v else None
            c[f"{name}_max"] = float(np.max(v)) if v else None
    return out


def table_part(paths: list[str]) -> dict:
    out = {}
    for p in paths:
        doc = json.loads((common.ROOT / p).read_text())
        pairs = paired(doc["loop"]["trials"], "emg-closed", "emg-closed+effort")
        out[p] = pairs
        o = pairs["overall"]
        log(f"{Path(p).name}: only emg-closed {o['only_emg-closed']}, only +effort "
            f"{o['only_emg-closed+effort']} (p {o['sign_test_p']:.2f}), hold effort "
            f"{o['hold_effort_mean']:.3f}, closure {o['hold_closure_rad_mean']:.3f} rad")
    return out


def _stats(label: np.ndarray, pred: np.ndarray) -> dict:
    """`evaluate.effort.effort_summary`, with the fit's slope and both 95th percentiles."""
    from dexemg_cli.evaluate.effort import effort_summary

    ok = np.isfinite(label) & np.isfinite(pred)
    x, y = label[ok], pred[ok]
    if len(x) < 3:
        return {"frames": int(len(x))}
    slope = float(np.polyfit(x, y, 1)[0]) if x.std() > 0 else None
    return {**effort_summary(pred, label, ok), "slope": slope,
            "label_p95": float(np.percentile(x, 95)), "pred_p95": float(np.percentile(y, 95))}


def head_part(model: Path, user: int, seconds: float) -> dict:
    """Decoded vs labelled effort on a held-out user's protocol session (no file written)."""
    from dexemg_cli.model import load_checkpoint, predict_session_effort
    from dexemg_cli.synth import load_synth_config
    from dexemg_cli.synth.engine import SynthEngine

    config = load_synth_config(None, user=user, session=0, duration_s=seconds)
    engine = SynthEngine(config)
    total = round(seconds * config.emg_rate_hz)
    emg, emg_t, eff_t, eff = [], [], [], []
    while engine.samples_done < total:
        b = engine.next_block(min(round(config.emg_rate_hz), total - engine.samples_done))
        emg.append(b.emg_uV)
        emg_t.append(b.emg_t_ns)
        eff_t.append(b.effort_t_ns)
        eff.append(b.effort)
    emg_uV, t_ns = np.concatenate(emg), np.concatenate(emg_t)
    label_t, label = np.concatenate(eff_t), np.concatenate(eff)
    segments = engine.segments(int(t_ns[-1]) + 1, int(t_ns[-1]) + 1)  # (start, end, seg)
    ckpt = load_checkpoint(model)
    t_idx, _, pred = predict_session_effort(ckpt, emg_uV, config.emg_rate_hz, mode="stream")
    if pred is None:
        return {"note": "this checkpoint has no effort output"}
    frame_t = t_ns[t_idx]
    lab = np.interp(frame_t, label_t, label, left=np.nan, right=np.nan)
    task = np.full(len(frame_t), "free", dtype=object)
    for start_ns, end_ns, seg in segments:
        task[(frame_t >= start_ns) & (frame_t < end_ns)] = seg.label
    out = {"user": user, "session": 0, "seconds": seconds, "overall": _stats(lab, pred),
           "per_task": {k: _stats(lab[task == k], pred[task == k])
                        for k in sorted(set(task.tolist()))}}
    o = out["overall"]
    log(f"head: MAE {o['mae']:.3f}, r {o['pearson_r']:.2f}, slope {o['slope']:.2f}, mean label "
        f"{o['mean_label']:.3f} vs decoded {o['mean_pred']:.3f}")
    return out


def _trial_effort(log_path: Path, script, first_tick_s: float) -> dict:
    """Per phase of the first attempt: mean decoded effort, closure added, fingers in contact.
    The log's first effort record is the first tick's (trial time `first_tick_s`)."""
    from dexemg_cli.hands.skeletons import FINGERS
    from dexemg_cli.session import Session

    with Session(log_path) as s:
        msgs = s.json_messages("/model/effort")
    if not msgs:
        return {}
    t = np.array([first_tick_s + (m[0] - msgs[0][0]) / 1e9 for m in msgs])
    effort = np.array([m[1]["effort"] for m in msgs])
    closure = np.array([m[1]["closure_rad"] for m in msgs])
    fingers = np.array([[f in m[1].get("fingers", []) for f in FINGERS] for m in msgs])
    phase = np.array([script.phase_names[script.phase_at(x)[0]]
                      if 0 <= x < script.duration_s else "after" for x in t])
    groups = {"grasp": phase == "grasp", "hold": np.isin(phase, HOLD_PHASES)}
    groups["rest"] = ~(groups["grasp"] | groups["hold"])
    out = {}
    for name, m in groups.items():
        if not m.any():
            continue
        n_contact = fingers[m, 1:].sum(axis=1)
        out[name] = {"ticks": int(m.sum()), "effort_mean": float(effort[m].mean()),
                     "effort_max": float(effort[m].max()),
                     "closure_mean_rad": float(closure[m].mean()),
                     "closure_max_rad": float(closure[m].max()),
                     "contact_share": {f: float(fingers[m, i].mean())
                                       for i, f in enumerate(FINGERS)},
                     "pinch_share": float(((n_contact > 0) & (n_contact <= 2)).mean())}
    return out


def parse_cells(text: str) -> list[tuple[str, str]]:
    """"condition:category,…" (or "all") → [(condition, category)]."""
    from dexemg_cli.sim import bench

    if text == "all":
        config = bench.BenchConfig()
        return [(c, k) for c in config.conditions for k in config.categories]
    cells = []
    for item in text.split(","):
        cond, _, cat = item.partition(":")
        if cond not in bench.CONDITIONS or cat not in bench.CATEGORIES:
            raise SystemExit(f"--cells {item!r}: use CONDITION:CATEGORY of the grasp table")
        cells.append((cond, cat))
    return cells


def parse_mappings(text: str) -> list[tuple[float, str]]:
    """"GAIN/WRAP,…" → [(gain_rad, wrap_closes)] (WRAP: distal or all)."""
    out = []
    for item in text.split(","):
        gain, _, wrap = item.partition("/")
        if wrap not in ("distal", "all"):
            raise SystemExit(f"--mappings {item!r}: use GAIN/distal or GAIN/all")
        out.append((float(gain), wrap))
    return out


def loop_part(model: Path, cells: list[tuple[str, str]], trials: int,
              mappings: list[tuple[float, str]]) -> dict:
    from dexemg_cli.sim import bench
    from dexemg_cli.sim.loop_spec import LoopBench
    from dexemg_cli.sim.loop_trial import run_loop_trial
    from dexemg_cli.teleop.config import TeleopConfig

    config = bench.BenchConfig(trials=trials)
    controls: list[tuple[str, tuple[float, str] | None]] = [("emg-closed", None)]
    controls += [("emg-closed+effort", m) for m in mappings]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for cond, cat in cells:
            for k in range(trials):
                setup = bench.trial_setup(config, cond, cat, k)
                scene = bench.build_trial_scene(setup)
                script = bench.script_for(setup, scene)
                for control, mapping in controls:
                    cfg = TeleopConfig()
                    if mapping is not None:
                        cfg = replace(cfg, effort=replace(cfg.effort, gain_rad=mapping[0],
                                                          wrap_closes=mapping[1]))
                    spec = LoopBench(model=model, teleop_config=cfg)
                    path = Path(tmp) / f"{cond}-{cat}-{k}-{len(rows)}.mcap"
                    ticks: list[float] = []
                    r = run_loop_trial(setup, spec, control, log=path,
                                       on_tick=lambda _s, t_s, ticks=ticks: ticks.append(t_s))
                    phases = (_trial_effort(path, script, ticks[0])
                              if mapping is not None and ticks else {})
                    path.unlink(missing_ok=True)
                    t = r.result
                    rows.append({"condition": cond, "category": cat, "object": t.object_name,
                                 "trial": k, "control": control,
                                 "mapping": None if mapping is None else f"{mapping[0]:g}/"
                                                                         f"{mapping[1]}",
                                 "outcome": t.outcome, "success": t.success,
                                 "one_shot_success": r.one_shot_success, "dropped": t.dropped,
                                 "crushed": t.crushed, "attempts": r.attempts_used,
                                 "reactions": [kind for _, kind in r.reactions],
                                 "hold_effort": r.hold_effort,
                                 "hold_closure_rad": r.hold_effort_closure_rad,
                                 "phases": phases})
                log(f"{cond} {cat} trial {k}: " + ", ".join(
                    f"{x['mapping'] or x['control']}: {x['outcome']}"
                    for x in rows[-len(controls):]))
    return {"trials_per_cell": trials, "mappings": [f"{g:g}/{w}" for g, w in mappings],
            "summary": loop_summary(rows, cells, mappings), "trials": rows}


def loop_summary(rows: list[dict], cells: list[tuple[str, str]],
                 mappings: list[tuple[float, str]]) -> dict:
    """Per cell (and all cells) and mapping: successes against emg-closed on the same trials,
    the trials only one of them placed (sign test), outcome flips, and the effort's figures."""
    from dexemg_cli.sim.stats import wilson_interval

    summary = {}
    groups = [(f"{c}:{k}", [(c, k)]) for c, k in cells] + [("all", cells)]
    for name, members in groups:
        cell = [x for x in rows if (x["condition"], x["category"]) in members]
        base = {(x["condition"], x["category"], x["trial"]): x for x in cell
                if x["mapping"] is None}
        n_base = sum(b["success"] for b in base.values())
        for gain, wrap in mappings:
            key = f"{gain:g}/{wrap}"
            mine = [x for x in cell if x["mapping"] == key]
            pair = [(base[(x["condition"], x["category"], x["trial"])], x) for x in mine]
            only_base = sum(b["success"] and not x["success"] for b, x in pair)
            only_eff = sum(x["success"] and not b["success"] for b, x in pair)
            hold = [x["phases"].get("hold", {}) for x in mine]
            n = sum(x["success"] for x in mine)
            summary[f"{name}@{key}"] = {
                "trials": len(mine), "successes": n,
                "sr_ci95": list(wilson_interval(n, len(mine))),
                "emg_closed_successes": n_base,
                "emg_closed_sr_ci95": list(wilson_interval(n_base, len(base))),
                "only_emg_closed": only_base, "only_effort": only_eff,
                "outcome_flips": sum(b["outcome"] != x["outcome"] for b, x in pair),
                "sign_test_p": sign_test_p(only_base, only_eff),
                "drops": sum(x["dropped"] for x in mine),
                "emg_closed_drops": sum(b["dropped"] for b in base.values()),
                "hold_effort_mean": _mean([h.get("effort_mean") for h in hold]),
                "hold_closure_mean_rad": _mean([h.get("closure_mean_rad") for h in hold]),
                "hold_closure_max_rad": _mean([h.get("closure_max_rad") for h in hold]),
                "hold_pinch_share": _mean([h.get("pinch_share") for h in hold]),
                "hold_contact_share": {f: _mean([h.get("contact_share", {}).get(f)
                                                 for h in hold])
                                       for f in ("thumb", "index", "middle", "ring", "pinky")},
            }
            s = summary[f"{name}@{key}"]
            log(f"{name} {key}: {n}/{len(mine)} vs emg-closed {n_base}, only emg-closed "
                f"{only_base}, only effort {only_eff}, flips {s['outcome_flips']}")
    return summary


def _mean(values: list) -> float | None:
    v = [x for x in values if x is not None and np.isfinite(x)]
    return float(np.mean(v)) if v else None


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "2 trials of 2 cells, a 30 s head session")
    ap.add_argument("--model", type=Path, default=SAMPLE_MODEL)
    ap.add_argument("--part", choices=("all", "table", "head", "loop"), default="all")
    ap.add_argument("--tables", default=",".join(TABLES), help="comma list of grasp-table JSONs")
    ap.add_argument("--user", type=int, default=3, help="held-out user of the head part")
    ap.add_argument("--head-s", type=float, default=120.0, help="seconds of the head session")
    ap.add_argument("--cells", default=CELLS,
                    help="comma list of condition:category, or all (the grasp table's 15)")
    ap.add_argument("--trials", type=int, default=6, help="loop trials per cell")
    ap.add_argument("--mappings", default=MAPPINGS,
                    help="comma list of GAIN/WRAP: the effort gain (rad per unit) and which "
                         "joints close in a wrap (distal or all)")
    args = common.parse(ap, {"trials": 2, "head_s": 30.0,
                             "cells": "trained:deformable,unseen:cylinder"})
    model = args.model.resolve()
    out: dict = {"model": common.project_path(model)}
    t0 = time.perf_counter()
    if args.part in ("all", "table"):
        out["table"] = table_part([p for p in args.tables.split(",") if p])
    if args.part in ("all", "head"):
        out["head"] = head_part(model, args.user, args.head_s)
    if args.part in ("all", "loop"):
        out["loop"] = loop_part(model, parse_cells(args.cells), args.trials,
                                parse_mappings(args.mappings))
    out["wall_s"] = time.perf_counter() - t0
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)),
                         out, started)


if __name__ == "__main__":
    main()
