"""The loop rows' tables and statistics: SR and DR one-shot and with retry, comparisons,
grasp discrimination and the safety summary, from the trials' results alone.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from dexemg_cli.sim.loop_results import LoopTrialResult
from dexemg_cli.sim.loop_spec import LATCH, parse_control
from dexemg_cli.sim.stats import compare, reference_pairs, wilson_interval


def loop_table(results: Sequence[LoopTrialResult]) -> dict:
    """control → condition → (category | "overall") → one-shot and with-retry SR, DR, attempts.

    One-shot: the first attempt alone (success needs it to succeed without a retry); with
    retry: the trial's final attempt. DR = drops / grasps of the same attempt.
    """
    table: dict = {}
    for r in results:
        t = r.result
        for cat in (t.category, "overall"):
            cell = table.setdefault(t.controller, {}).setdefault(t.condition, {}).setdefault(
                cat, {"trials": 0, "one_shot_successes": 0, "successes": 0, "one_shot_grasps": 0,
                      "one_shot_drops": 0, "grasps": 0, "drops": 0, "attempts": 0,
                      "corrections": 0, "crushes": 0})
            cell["trials"] += 1
            cell["one_shot_successes"] += r.one_shot_success
            cell["successes"] += t.success
            cell["one_shot_grasps"] += r.one_shot_grasped
            cell["one_shot_drops"] += r.one_shot_dropped
            cell["grasps"] += t.grasped
            cell["drops"] += t.dropped
            cell["crushes"] += t.crushed
            cell["attempts"] += r.attempts_used
            cell["corrections"] += sum(k in ("squeeze", "tighten") for _, k in r.reactions)
            if np.isfinite(r.hold_error_rad):
                cell.setdefault("hold_error_rad", []).append(r.hold_error_rad)
                cell.setdefault("hold_closing_error_rad", []).append(r.hold_closing_error_rad)
    for conds in table.values():
        for cells in conds.values():
            for c in cells.values():
                n = c["trials"]
                c["one_shot_sr"] = c["one_shot_successes"] / n
                c["sr"] = c["successes"] / n
                c["one_shot_dr"] = c["one_shot_drops"] / max(c["one_shot_grasps"], 1)
                c["dr"] = c["drops"] / max(c["grasps"], 1)
                c["attempts_mean"] = c["attempts"] / n
                c["one_shot_sr_ci95"] = list(wilson_interval(c["one_shot_successes"], n))
                c["sr_ci95"] = list(wilson_interval(c["successes"], n))
                c["dr_ci95"] = list(wilson_interval(c["drops"], c["grasps"]))
                c["crush_rate"] = c["crushes"] / n
                c["crush_ci95"] = list(wilson_interval(c["crushes"], n))
                for key in ("hold_error_rad", "hold_closing_error_rad"):
                    values = c.pop(key, [])
                    c[key] = float(np.mean(values)) if values else None
    return table


def loop_comparisons(table: dict) -> list[dict]:
    """Each EMG row against the glove (its ceiling), and each row with the effort mapped
    against the same row without it (what the mapping changed; latched rows against latched
    ones), per condition and category, one-shot and with retry: Fisher's exact test on SR
    (`sim.stats`)."""
    out = []
    pairs = reference_pairs(list(table))
    for control in table:
        base, effort, latch = parse_control(control)
        without = base + (LATCH if latch else "")
        if effort and without in table:
            pairs.append((control, without))
    for a, b in pairs:
        for cond, cells in table[a].items():
            for cat, ca in cells.items():
                cb = table[b].get(cond, {}).get(cat)
                if cb is None:
                    continue
                for key, label in (("one_shot_successes", "one-shot"),
                                   ("successes", "with retry")):
                    c = compare(a, b, cond, cat, ca[key], ca["trials"], cb[key], cb["trials"])
                    out.append({**c.as_dict(), "attempt": label})
    return out


def hold_discrimination(holds: Iterable[tuple[str, str, str, Sequence[float],
                                               Sequence[float]]]) -> dict:
    """control → condition → grasp discrimination (`evaluate.metrics.posture_discrimination`)
    of holds given as (control, condition, category, commanded hold posture, planned one):
    per category the mean over its holds, commanded against planned."""
    from dexemg_cli.evaluate.metrics import posture_discrimination

    groups: dict = {}
    for control, condition, category, posture, plan in holds:
        cell = groups.setdefault(control, {}).setdefault(condition, {}).setdefault(
            category, ([], []))
        cell[0].append(posture)
        cell[1].append(plan)
    return {control: {cond: posture_discrimination(
                {c: np.mean(d, axis=0) for c, (d, _) in cats.items()},
                {c: np.mean(pl, axis=0) for c, (_, pl) in cats.items()})
                for cond, cats in conds.items()}
            for control, conds in groups.items()}


def loop_discrimination(results: Sequence[LoopTrialResult]) -> dict:
    """`hold_discrimination` of the trials' first-attempt holds: how much of the plans'
    difference between two grasps the decoded commands keep (trials without a hold are left
    out)."""
    return hold_discrimination((r.result.controller, r.result.condition, r.result.category,
                                r.hold_posture_rad, r.hold_plan_rad)
                               for r in results if r.hold_posture_rad)


def loop_report(rows: Sequence[LoopTrialResult]) -> dict:
    """What every report of the loop rows carries: the safety summary, the one-shot and
    with-retry table, its comparisons, the grasp discrimination and every trial."""
    table = loop_table(rows)
    return {"summary": loop_summary(rows), "table": table,
            "comparisons": loop_comparisons(table),
            "grasp_discrimination": loop_discrimination(rows),
            "trials": [r.as_dict() for r in rows]}


def loop_summary(rows: Sequence[LoopTrialResult]) -> str:
    """One line over the loop trials of a grasp table: ticks, safety counters, limits."""
    ticks = [r.teleop for r in rows]
    counters = [t.counters for t in ticks]
    return (f"{len(rows)} loop trials, {sum(t.ticks for t in ticks)} ticks, "
            f"{sum(t.missed_ticks for t in ticks)} missed, model update p99 max "
            f"{max(t.update_ms_p99 for t in ticks):.1f} ms, clamped "
            f"{sum(c.clamped for c in counters)}, collision-projected "
            f"{sum(c.collisions_rejected for c in counters)}, non-finite rejected "
            f"{sum(c.emg_nonfinite + c.predictions_rejected for c in counters)}, commands "
            f"out of limits {sum(r.commands.max_limit_excess_rad > 1e-9 for r in rows)}")
