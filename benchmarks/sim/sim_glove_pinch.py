"""The pinch's bounded depth ([grasp] pinch_squeeze_m) measured: the stored runs compared.

Reads, without rerunning any trial:
- the first-attempt closing traces of the glove's tiny-object pinches (`sim_glove_grasp.py
  --variant failing_pinch_*`: the 22 mm bead and the 20 mm cube, oracle and glove on the same
  trials) for the shipped retarget config and each pinch depth: per object the outcomes, how
  far the closing fingers push the object before the lift, where the thumb–index pinch meets
  relative to the object's centre at the lift's start (wrist frame), the free-space
  thumb–index gap against the plan's, the index's closure against the plan at the lift's
  start, and the retargeter's time per frame;
- the glove rows (`sim_glove.py --glove-only --variant pinch_*`) against the shipped config's
  stored row: SR with retry and one-shot per condition, Fisher's exact test over the 150
  trials, the paired sign test over the same trials, and every object whose count moved;
- and (computed, a few seconds) the operator's scaled thumb–finger distances at the grasp
  plan's closed posture on the tiny objects and the 50 mm ball.

    .venv/bin/python benchmarks/sim/sim_glove_pinch.py

Writes benchmarks/results/sim/sim_glove_pinch.json (and .md).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

RESULTS = common.RESULTS / "sim"
DEPTHS_MM = (5, 10, 15)
# per config, the closing-trace runs: the bead and cube, and the 16 mm die (the object the
# bounded pinch loses)
TRACES = {"shipped": ("sim_glove_grasp.failing_pinch_off.json",
                      "sim_glove_grasp.die_pinch_off.json"),
          **{f"pinch {mm} mm": (f"sim_glove_grasp.failing_pinch_{mm}mm.json",
                                *(("sim_glove_grasp.die_pinch_10mm.json",) if mm == 10 else ()))
             for mm in DEPTHS_MM}}
BASE_ROW = "sim_glove.pinky_squeeze.json"  # the shipped config's glove row (same settings)
ROWS = {f"pinch {mm} mm": f"sim_glove.pinch_{mm}mm.json" for mm in DEPTHS_MM}


def _read(name: str) -> dict | None:
    path = RESULTS / name
    return json.loads(path.read_text()) if path.is_file() else None


def _mean(values: list[float]) -> float | None:
    return round(float(np.mean(values)), 1) if values else None


def trace_summary(doc: dict) -> dict:
    """Per object: the glove's outcomes and first-attempt closing figures (means over trials),
    the oracle's outcomes and figures beside them."""
    out: dict[str, dict] = {}
    for cell in doc["cells"].values():
        for t in cell["trials"]:
            row = out.setdefault(t["object"], {"oracle": [], "glove": [], "free_space": []})
            row["oracle"].append(t["oracle"])
            row["glove"].append(t["glove"])
            row["free_space"].append(t["free_space"])
    summary = {}
    for obj, row in out.items():
        fs = row["free_space"][0]
        per = {"plan_index_gap_mm": fs["plan_gap_mm"]["index"],
               "glove_index_gap_mm": fs["glove_gap_mm"]["index"],
               "glove_pinch_point_from_plan_mm": fs["pinch_point_offset_mm"]}
        for control in ("oracle", "glove"):
            trials = row[control]
            closing = [t["closing"] for t in trials]
            off = [np.subtract(c["pinch_in_wrist_mm"], c["object_in_wrist_mm"]) for c in closing
                   if c.get("pinch_in_wrist_mm") is not None]
            at_lift = [t["at_lift"] for t in trials if t.get("at_lift")]
            per[control] = {
                "outcomes": [t["outcome"] for t in trials],
                "successes": sum(t["outcome"] == "success" for t in trials),
                "push_before_lift_mm": _mean([c["push_before_lift_mm"] for c in closing]),
                "push_range_mm": [min(c["push_before_lift_mm"] for c in closing),
                                  max(c["push_before_lift_mm"] for c in closing)],
                "pinch_off_centre_mm": _mean([float(np.linalg.norm(o)) for o in off]),
                "pinch_off_centre_x_mm": _mean([float(o[0]) for o in off]),
                "lift_mm": _mean([c["lift_mm"] for c in closing if c.get("lift_mm") is not None]),
                "index_vs_plan_at_lift_rad": (round(float(np.mean(
                    [a["vs_plan_rad"]["index"] for a in at_lift])), 2) if at_lift else None),
                "thumb_index_force_at_lift_n": ([round(float(np.mean(
                    [a["force_n"][f] for a in at_lift])), 1) for f in ("thumb", "index")]
                    if at_lift else None),
                "thumb_index_force_hold_mean_n": ([round(float(np.mean(
                    [t["hold_mean"]["force_n"][f] for t in trials if t.get("hold_mean")])), 1)
                    for f in ("thumb", "index")] if at_lift else None),
                "turn_in_hand_deg": _mean([c["turn_in_hand_deg"] for c in closing]),
                "one_shot": sum(t["attempts_used"] == 1 and t["outcome"] == "success"
                                for t in trials) if control == "glove" else None,
            }
        summary[obj] = per
    return summary


# (condition, category, trial) of the first trial of each tiny object and the 50 mm ball
HUMAN_PINCH_TRIALS = (("unseen", "tiny", 0), ("unseen", "tiny", 1), ("novel", "tiny", 0),
                      ("unseen", "sphere", 1))


def human_pinch_mm() -> dict:
    """The operator's thumb–finger distances (mm, scaled to the robot as the retargeter scales
    them) at the plan's closed posture, per object: what a pinch depth is subtracted from."""
    from dexemg_cli.sim import bench
    from dexemg_cli.sim.intent import human_posture, operator_hand, retargeter_for

    config = bench.BenchConfig()
    out = {}
    for condition, category, trial in HUMAN_PINCH_TRIALS:
        setup = bench.trial_setup(config, condition, category, trial)
        scene = bench.build_trial_scene(setup)
        script = bench.script_for(setup, scene)
        hand = operator_hand(scene.config.side)
        open_h = human_posture(script.open_rad, scene.joint_names, hand)
        closed_h = human_posture(script.closed_rad, scene.joint_names, hand, seed_rad=open_h)
        rt = retargeter_for(hand, scene.hand.retarget_config)
        targets = rt.targets_from_keypoints(hand.forward_kinematics(closed_h))
        term = rt.grasp
        assert term is not None
        names = ("index", "middle", "ring", "pinky")
        out[setup.obj.name] = {
            f: round(1000 * float(np.linalg.norm(targets[r] - targets[term.rows[0]])), 1)
            for f, r in zip(names, term.rows[1:], strict=True)}
    return out


def _successes(trials: list[dict], key: str = "success") -> int:
    return sum(bool(t[key]) for t in trials)


def row_comparison(base: dict, row: dict) -> dict:
    """One glove row against the base row, trial by trial (the same setups)."""
    from dexemg_cli.sim.stats import fisher_p, sign_test_p, wilson_interval

    b, r = base["wave22"]["loop_trials"], row["wave22"]["loop_trials"]
    key = {(t["condition"], t["category"], t["trial"]): t for t in b}
    paired = [(key[(t["condition"], t["category"], t["trial"])], t) for t in r]
    out: dict = {"conditions": {}}
    for cond in dict.fromkeys(t["condition"] for t in r):
        rows = [t for t in r if t["condition"] == cond]
        n, k = len(rows), _successes(rows)
        lo, hi = wilson_interval(k, n)
        out["conditions"][cond] = {"trials": n, "successes": k, "sr_ci95": [lo, hi],
                                   "one_shot_successes": _successes(rows, "one_shot_success"),
                                   "base_successes": _successes(
                                       [t for t in b if t["condition"] == cond]),
                                   "base_one_shot_successes": _successes(
                                       [t for t in b if t["condition"] == cond],
                                       "one_shot_success")}
    n, k, kb = len(r), _successes(r), _successes(b)
    out["all"] = {"trials": n, "successes": k, "base_successes": kb,
                  "sr_ci95": list(wilson_interval(k, n)),
                  "fisher_p": fisher_p(k, n, kb, len(b)),
                  "sign_test_p": sign_test_p(
                      sum(x["success"] and not y["success"] for y, x in paired),
                      sum(y["success"] and not x["success"] for y, x in paired))}
    moved = {}
    for cond in out["conditions"]:
        objs = dict.fromkeys(t["object_name"] for t in r if t["condition"] == cond)
        for obj in objs:
            here = [t for t in r if t["condition"] == cond and t["object_name"] == obj]
            there = [t for t in b if t["condition"] == cond and t["object_name"] == obj]
            if _successes(here) != _successes(there):
                moved[f"{cond} {obj}"] = f"{_successes(there)}/{len(there)} → " \
                                         f"{_successes(here)}/{len(here)}"
    out["objects_moved"] = moved
    out["glove_cpu_s"] = row["wave22"]["wall_s"].get("glove_cpu_s")
    return out


def markdown(doc: dict) -> str:
    lines = ["| config | object | glove outcomes | push before lift (mm) | pinch off centre "
             "(mm; x) | index vs plan at lift (rad) | thumb / index force, hold (N) | "
             "turn in hand (°) | free-space thumb–index gap (plan) |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|"]
    for name, objs in doc["traces"].items():
        for obj, s in objs.items():
            g = s["glove"]
            lines.append(f"| {name} | {obj} | {' '.join(g['outcomes'])} | "
                         f"{g['push_before_lift_mm']} | {g['pinch_off_centre_mm']}; "
                         f"{g['pinch_off_centre_x_mm']} | {g['index_vs_plan_at_lift_rad']} | "
                         f"{' / '.join(map(str, g['thumb_index_force_hold_mean_n'] or []))} | "
                         f"{g['turn_in_hand_deg']} | "
                         f"{s['glove_index_gap_mm']} ({s['plan_index_gap_mm']}) |")
    if not doc["rows"]:
        return "\n".join(lines)
    base = next(iter(doc["rows"].values()))
    lines += ["", "| glove row | " + " | ".join(base["conditions"])
              + " | all | Fisher p | sign p |", "|---|---:|---:|---:|---:|---:|---:|"]
    shipped = " | ".join(f"{c['base_successes']}/{c['trials']} (one-shot "
                         f"{c['base_one_shot_successes']})"
                         for c in base["conditions"].values())
    lines.append(f"| shipped | {shipped} | {base['all']['base_successes']}/"
                 f"{base['all']['trials']} | | |")
    for name, row in doc["rows"].items():
        conds = " | ".join(f"{c['successes']}/{c['trials']} (one-shot {c['one_shot_successes']})"
                           for c in row["conditions"].values())
        a = row["all"]
        lines.append(f"| {name} | {conds} | {a['successes']}/{a['trials']} | "
                     f"{a['fisher_p']:.2g} | {a['sign_test_p']:.2g} |")
    return "\n".join(lines)


def main() -> None:
    started = common.start()
    parser = common.parser(__doc__, "the same run (it reads stored results: seconds)")
    args = common.parse(parser)
    traces: dict[str, dict] = {}
    timing: dict[str, dict] = {}
    for name, files in TRACES.items():
        for f in files:
            if (d := _read(f)) is not None:
                traces.setdefault(name, {}).update(trace_summary(d))
                timing.setdefault(name, {})[f] = d.get("retarget_ms_per_frame")
    base = _read(BASE_ROW)
    if base is None or not traces:
        raise SystemExit(f"needs {BASE_ROW} and the sim_glove_grasp failing_pinch_* results")
    rows = {name: row_comparison(base, d) for name, f in ROWS.items() if (d := _read(f))}
    doc = {"base_row": BASE_ROW, "traces_from": TRACES, "rows_from": ROWS, "traces": traces,
           "retarget_ms_per_frame": timing, "rows": rows,
           "human_pinch_mm": human_pinch_mm()}
    doc["markdown"] = markdown(doc)
    path = common.results_path(__file__, variant=common.default_variant(args))
    common.write_results(path, doc, started)
    common.write_text(path.with_suffix(".md"), doc["markdown"] + "\n")
    print(doc["markdown"])


if __name__ == "__main__":
    main()
