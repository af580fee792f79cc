"""Why the glove wipes 1 of 20 where the plan wipes 14: the retargeted sponge hold, and what a
wider pinch-contact threshold changes.

Three parts, each for the shipped retarget config and the contact-threshold variants
(`benchmarks/sim/configs/wave22-manus-25.contact_{40,45}mm.toml`: `[grasp] project_dist_m`
40 / 45 mm instead of 30, the same 20 mm hysteresis band):

1. **The hold** (computed, seconds): the wiping grasp (`tasks.WIPE_GRASP`) and the grasp
   table's deformable squeeze on the sponge, planned as wiping trial 0 plans them; the
   operator's human intent for the closed posture (`sim.intent.human_posture`), its scaled
   thumb–finger distances as the retargeter reads them, which pairs enter contact or wrap,
   and the thumb–finger gaps of the retargeted hold against the plan's (free space).
2. **The cost elsewhere** (computed, about a minute): the share of glove frames with some
   thumb–index or thumb–middle pair below the threshold, per protocol block and phase, over
   three of the benchmark preset's training sessions (`runs/bench_pinky`, made by `dexemg
   record --preset benchmark`): a threshold that catches the sponge also catches whatever
   else the hand does at that distance (rest, free motion, in-hand rotation).
3. **The outcome** (read, stored): the glove row of the wiping task through the teleop loop
   (`sim_bench.py --only wiping --glove-only --retarget-config PATH --jobs 1 --variant
   contact_NNmm`; the shipped config's row from `sim_wiping_loop.glove_tasks.json`) and of the
   grasp table (`sim_glove.py --glove-only --trials 10 --conditions trained,unseen,novel
   --imported-trials 0 --retarget-config PATH --variant contact_NNmm`; shipped:
   `sim_glove.pinky_squeeze.json`).

    .venv/bin/python benchmarks/sim/sim_wipe_grasp.py

Writes benchmarks/results/sim/sim_wipe_grasp.json (and .md).
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

RESULTS = common.RESULTS / "sim"
CONFIGS = common.BENCHMARKS / "sim" / "configs"
SHIPPED = "wave22-manus-25"
# label → (retarget config, its stored wiping glove row, its stored grasp-table glove row)
VARIANTS = {
    "shipped (30 mm)": (SHIPPED, "sim_wiping_loop.glove_tasks.json",
                        "sim_glove.pinky_squeeze.json"),
    **{f"contact {mm} mm": (str(CONFIGS / f"wave22-manus-25.contact_{mm}mm.toml"),
                            f"sim_wiping_loop.contact_{mm}mm.json",
                            f"sim_glove.contact_{mm}mm.json") for mm in (40, 45)}}
SESSIONS = ("u0_s0", "u1_s1", "u2_s2")


def _stored(name: str) -> dict | None:
    """A stored results file of this folder, or None when it is not there."""
    path = RESULTS / name
    return json.loads(path.read_text()) if path.is_file() else None

def _stored_rows(column: int):
    """(label, stored document) of each variant whose results file in VARIANTS' `column` (1:
    the wiping glove row, 2: the grasp table's) is there."""
    for label, variant in VARIANTS.items():
        doc = _stored(variant[column])
        if doc is not None:
            yield label, doc


def hold_part() -> dict:
    """Per grasp and config: the human pair distances, contact and wrap, and the gaps."""
    from dexemg_cli.hands.skeletons import FINGERS
    from dexemg_cli.sim import tasks
    from dexemg_cli.sim.intent import (
        human_posture,
        operator_hand,
        retarget_posture,
        retargeter_for,
    )
    from dexemg_cli.sim.script import hand_kinematics, plan_trial

    obj, _, xy, yaw, scene = tasks.task_scene(0, 0, tasks.WIPING_CATEGORY, "right",
                                              tasks.region_mjcf())
    kin = hand_kinematics(scene.hand)
    floor = tasks.WIPE_REGION_THICK_M - tasks.PLACE_CLEARANCE_M - tasks.WIPE_PRESS_M
    names = scene.joint_names
    hand = operator_hand("right")
    prefix = "right_"

    def gaps(q) -> list[float]:
        posture = {n.removeprefix(prefix): float(v) for n, v in zip(names, q, strict=True)}
        tips = {f: kin.tip(f, posture) for f in FINGERS}
        return [round(1000 * float(np.linalg.norm(tips[f] - tips["thumb"])), 1)
                for f in FINGERS[1:]]

    out: dict = {}
    for grasp_name, grasp in (("wiping hold", tasks.WIPE_GRASP), ("grasp-table squeeze", None)):
        args = (obj, xy, yaw, tasks.sweep_start_xy(), names, "right",
                scene.config.wrist_start_m, kin, np.zeros(3), floor)
        script = plan_trial(*args, grasp) if grasp is not None else plan_trial(*args)
        open_h = human_posture(script.open_rad, names, hand)
        closed_h = human_posture(script.closed_rad, names, hand, seed_rad=open_h)
        row: dict = {"plan_gap_mm": gaps(script.closed_rad)}
        for label, (config, _, _) in VARIANTS.items():
            retargeter = retargeter_for(hand, config)
            targets = retargeter.targets_from_keypoints(hand.forward_kinematics(closed_h))
            g = retargeter.grasp
            retargeter.reset()
            g.set_targets(targets)
            glove = retarget_posture(closed_h, names, hand, config=config)
            row[label] = {
                "human_distance_mm": [round(1000 * float(d), 1)
                                      for d in g.thumb_distances_m(targets)],
                "in_contact": [FINGERS[1 + i] for i in np.flatnonzero(g.in_contact)],
                "wrapping": [FINGERS[1 + i] for i in np.flatnonzero(g.wrapping)],
                "glove_gap_mm": gaps(glove)}
        out[grasp_name] = row
    return out


def protocol_part() -> dict | None:
    """Share of glove frames (every 4th) with a thumb–index/middle distance below each
    threshold, per block:phase of the preset's training sessions."""
    from dexemg_cli.retarget.config import load_config
    from dexemg_cli.retarget.solver import Retargeter
    from dexemg_cli.session import Session

    folder = common.ROOT / "runs" / "bench_pinky"
    if not all((folder / f"{s}.mcap").is_file() for s in SESSIONS):
        return None
    distances: dict[str, list[float]] = defaultdict(list)
    for name in SESSIONS:
        with Session(folder / f"{name}.mcap") as session:
            kf = session.keypoints()
            segments = session.segments()
        retargeter = Retargeter(load_config(SHIPPED), side="right")
        retargeter.calibrate_scale(kf.positions_m.astype(float), kf.valid)
        g = retargeter.grasp
        label = np.full(len(kf.t_ns), "other", dtype=object)
        for seg in segments:
            inside = (kf.t_ns >= seg.start_ns) & (kf.t_ns < seg.end_ns)
            block = seg.label if seg.label != "grasp" else f"grasp {seg.phase or 'hold'}"
            label[inside] = block
        for i in range(0, len(kf.t_ns), 4):
            if not kf.valid[i].all():
                continue
            targets = retargeter.targets_from_keypoints(kf.positions_m[i].astype(float))
            distances[str(label[i])].append(float(g.thumb_distances_m(targets)[:2].min()))
    thresholds = {"30 mm": 0.030, "40 mm": 0.040, "45 mm": 0.045}
    return {block: {"frames": len(d), **{k: round(float(np.mean(np.asarray(d) < v)), 3)
                                         for k, v in thresholds.items()}}
            for block, d in sorted(distances.items())}


def wiping_rows() -> dict:
    out = {}
    for label, doc in _stored_rows(1):
        trials = [t for t in doc["trials"] if t["controller"] == "glove"]
        row = doc["table"]["glove"]
        losses: dict[str, int] = defaultdict(int)
        for t in trials:
            for pick in t.get("picks") or []:
                if pick.get("lost_in"):
                    losses[" ".join(pick["lost_in"].split()[:2])] += 1
        out[label] = {k: row[k] for k in ("trials", "grasp", "one_shot", "with_retry")} | {
            "mean_coverage": round(float(np.mean([t["coverage"] for t in trials])), 3),
            "held_to_the_end_below_80pct": sum(
                1 for t in trials if not t["execution"] and any(
                    p.get("grasped") and not p.get("lost_in") and p.get("coverage") is not None
                    for p in t.get("picks") or [])),
            "sponge_slipped_in": dict(losses)}
    return out


def glove_rows() -> dict:
    out = {}
    for label, doc in _stored_rows(2):
        trials = [t for t in doc["wave22"]["loop_trials"] if t["controller"] == "glove"]
        row: dict = {}
        for cond in ("trained", "unseen", "novel"):
            mine = [t for t in trials if t["condition"] == cond]
            row[cond] = {"trials": len(mine), "with_retry": sum(t["success"] for t in mine),
                         "one_shot": sum(t["one_shot_success"] for t in mine)}
        row["objects"] = {}
        for t in trials:
            key = f"{t['condition']} {t['object_name']}"
            cell = row["objects"].setdefault(key, [0, 0])
            cell[0] += bool(t["success"])
            cell[1] += 1
        out[label] = row
    return out


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "the same (it computes a few postures and reads stored rows)")
    common.parse(ap)
    doc = {"benchmark": "sim_wipe_grasp", "hold": hold_part(), "protocol": protocol_part(),
           "wiping_glove": wiping_rows(), "grasp_table_glove": glove_rows()}
    base = doc["grasp_table_glove"].get("shipped (30 mm)")
    if base:
        from dexemg_cli.sim.stats import fisher_p

        n_base = sum(base[c]["with_retry"] for c in ("trained", "unseen", "novel"))
        for row in doc["grasp_table_glove"].values():
            n = sum(row[c]["with_retry"] for c in ("trained", "unseen", "novel"))
            row["all"] = n
            row["fisher_p_vs_shipped"] = fisher_p(n, 150, n_base, 150)
            row["objects_moved"] = {k: f"{base['objects'][k][0]} -> {v[0]} of {v[1]}"
                                    for k, v in row["objects"].items()
                                    if k in base["objects"] and v[0] != base["objects"][k][0]}
    common.write_report(__file__, doc, started, render(doc))


def render(doc: dict) -> str:
    lines = ["| grasp | config | human thumb–finger distance (mm) | in contact | wrapping | "
             "glove gap (mm) | plan gap (mm) |", "|---|---|---|---|---|---|---|"]
    for grasp, row in doc["hold"].items():
        for label in VARIANTS:
            r = row[label]
            lines.append(f"| {grasp} | {label} | {r['human_distance_mm']} | "
                         f"{', '.join(r['in_contact']) or '–'} | "
                         f"{', '.join(r['wrapping']) or '–'} | {r['glove_gap_mm']} | "
                         f"{row['plan_gap_mm']} |")
    if doc["protocol"]:
        lines += ["", "| block (training sessions) | frames | < 30 mm | < 40 mm | < 45 mm |",
                  "|---|---:|---:|---:|---:|"]
        for block, r in doc["protocol"].items():
            lines.append(f"| {block} | {r['frames']} | {r['30 mm']:.0%} | {r['40 mm']:.0%} | "
                         f"{r['45 mm']:.0%} |")
    lines += ["", "| wiping, glove row | grasp | one-shot | with retry | mean coverage | "
              "slipped in |", "|---|---:|---:|---:|---:|---|"]
    for label, r in doc["wiping_glove"].items():
        lines.append(f"| {label} | {r['grasp']}/{r['trials']} | {r['one_shot']}/{r['trials']} | "
                     f"{r['with_retry']}/{r['trials']} | {r['mean_coverage']:.2f} | "
                     f"{r['sponge_slipped_in']} |")
    lines += ["", "| grasp table, glove row | trained | unseen | novel | all 150 | p |",
              "|---|---:|---:|---:|---:|---:|"]
    for label, r in doc["grasp_table_glove"].items():
        cells = " | ".join(f"{r[c]['with_retry']}/{r[c]['trials']}"
                           for c in ("trained", "unseen", "novel"))
        p = r.get("fisher_p_vs_shipped")
        lines.append(f"| {label} | {cells} | {r.get('all', '–')} | "
                     f"{'–' if p is None else f'{p:.2g}'} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
