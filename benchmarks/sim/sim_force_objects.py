"""The fragile and heavy object categories: grip-force margins and their benchmark rows.

1. margins: on the fragile objects, the grip force (summed normal force of the hand's contacts,
   `Scene.grip_force_n`) held for the crush window, per trial, for the oracle's grip (the plan),
   the plan over-closed by 0.15 and 0.3 rad, the plan's retargeted grip (a glove's) and that
   over-closed by 0.1 rad; how many of each the crush judge counts as crushed. On the heavy
   objects, the outcome of the retargeted grip, it over-closed by 0.1 rad, and the plan.
2. rows: SR, DR and crush rate per category with 95 % Wilson intervals for the oracle and the
   glove (and, with --model, the error replay and the EMG loop rows emg-open and emg-closed,
   with --latch also emg-closed+latch, with --effort also emg-closed+effort: the decoded grip
   effort mapped onto the command, and with --torque-bound also emg-closed+effort+bound: the
   effort's grip-torque bound on) on the fragile and heavy categories.

    nice -n 10 .venv/bin/python benchmarks/sim/sim_force_objects.py --quick   # 2 + 1 trials
    nice -n 10 .venv/bin/python benchmarks/sim/sim_force_objects.py --margin-trials 6 --trials 4 \
        --model sample_data/emg2pose-synthetic.pt --no-emg-loop    # sim_force_objects.json
    nice -n 10 .venv/bin/python benchmarks/sim/sim_force_objects.py --no-margins --trials 4 \
        --model sample_data/emg2pose-synthetic.pt --latch --variant emg   # + EMG rows, latched
    nice -n 10 .venv/bin/python benchmarks/sim/sim_force_objects.py --no-margins --trials 4 \
        --model sample_data/emg2pose-synthetic.pt --latch --effort --variant emg_wrap
    nice -n 10 .venv/bin/python benchmarks/sim/sim_force_objects.py --no-margins --trials 4 \
        --model sample_data/emg2pose-synthetic.pt --effort --torque-bound --variant bound

Writes benchmarks/results/sim/sim_force_objects.json (sim_force_objects.NAME.json with --variant
NAME, .quick.json with --quick). Every number is measured in this run.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

if TYPE_CHECKING:
    from dexemg_cli.sim.emg_draw import EmgUser

FRAGILE_VARIANTS = (("oracle (plan)", 0.0, False), ("plan +0.15 rad", 0.15, False),
                    ("plan +0.3 rad", 0.3, False), ("retargeted", 0.0, True),
                    ("retargeted +0.1 rad", 0.1, True))
HEAVY_VARIANTS = (("retargeted", 0.0, True), ("retargeted +0.1 rad", 0.1, True),
                  ("oracle (plan)", 0.0, False))


def log(msg: str) -> None:
    print(f"[sim_force_objects {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def held_force_n(forces_n: list[float], ticks: int) -> float:
    """The largest force held for `ticks` consecutive control ticks (max of the rolling min)."""
    f = np.asarray(forces_n)
    if len(f) < ticks:
        return 0.0
    return float(np.lib.stride_tricks.sliding_window_view(f, ticks).min(axis=1).max())


def probe(category: str, variants, trials: int) -> dict:
    """Every variant on `trials` trials of each condition of `category`."""
    from dexemg_cli.sim import bench
    from dexemg_cli.sim.hand import sim_hand
    from dexemg_cli.sim.placement import CRUSH_WINDOW_S

    config = bench.BenchConfig(trials=trials, categories=(category,))
    hand = sim_hand("wave22", "right")
    window_ticks = int(round(CRUSH_WINDOW_S / bench.CONTROL_PERIOD_S)) + 1
    out = {}
    for name, delta, retargeted in variants:
        rows = []
        for cond in config.conditions:
            for k in range(trials):
                setup = bench.trial_setup(config, cond, category, k)
                forces: list[float] = []
                fingers = bench.over_closed_fingers(delta, hand if retargeted else None)
                r = bench.run_trial(setup, fingers, name,
                                    on_tick=lambda sc, t, f=forces: f.append(sc.grip_force_n()))
                rows.append({"condition": cond, "trial": k, "object": r.object_name,
                             "outcome": r.outcome, "crushed": r.crushed,
                             "held_force_n": held_force_n(forces, window_ticks),
                             "peak_force_n": max(forces)})
        held = [r["held_force_n"] for r in rows]
        out[name] = {
            "over_closure_rad": delta, "retargeted": retargeted, "trials": len(rows),
            "outcomes": {o: sum(r["outcome"] == o for r in rows)
                         for o in sorted({r["outcome"] for r in rows})},
            "crushed": sum(r["crushed"] for r in rows),
            "held_force_n": {"min": min(held), "median": float(np.median(held)),
                             "max": max(held)},
            "held_force_n_per_object": {
                o: {"median": float(np.median(v)), "max": max(v), "min": min(v)}
                for o in sorted({r["object"] for r in rows})
                for v in [[r["held_force_n"] for r in rows if r["object"] == o]]},
            "rows": rows,
        }
        log(f"  {category} {name}: {out[name]['outcomes']}, held force "
            f"{min(held):.0f} / {np.median(held):.0f} / {max(held):.0f} N (min/median/max)")
    return out


def rows_table(trials: int, model: Path | None, latch: bool, jobs: int,
               emg_loop: bool = True, effort: bool = False, torque_bound: bool = False,
               *, emg_user: EmgUser) -> dict:
    """Oracle, glove (and EMG loop, optionally latched, optionally with the decoded effort
    mapped, and with it optionally its grip-torque bound) rows on the force categories;
    `emg_user`: whose EMG the loop rows decode (`common.emg_user`)."""
    from dataclasses import asdict

    from dexemg_cli.sim import bench
    from dexemg_cli.sim.controllers import Controller
    from dexemg_cli.sim.loop_control import run_loop_benchmark
    from dexemg_cli.sim.loop_spec import (
        BOUND_CONTROL,
        CONTROLS,
        EFFORT_CONTROL,
        GLOVE,
        LATCH,
        LoopBench,
    )
    from dexemg_cli.sim.loop_tables import loop_comparisons, loop_table
    from dexemg_cli.sim.objects import FORCE_CATEGORIES
    from dexemg_cli.sim.scripted import Oracle, emg_control

    config = bench.BenchConfig(trials=trials, categories=FORCE_CATEGORIES)
    controllers: dict[str, Controller] = {"oracle": Oracle()}
    if model is not None:
        controllers["error-replay"] = emg_control(model, progress=lambda m: log("  " + m))
    t0 = time.perf_counter()
    oracle = bench.run_benchmark(config, controllers)
    log(f"  oracle (and error replay) rows in {time.perf_counter() - t0:.0f} s")
    controls: tuple[str, ...] = (GLOVE,)
    if model is not None and emg_loop:
        controls += CONTROLS + (("emg-closed" + LATCH,) if latch else ())
        controls += (EFFORT_CONTROL,) if effort else ()
        controls += (BOUND_CONTROL,) if effort and torque_bound else ()
    t0 = time.perf_counter()
    loop = run_loop_benchmark(config, LoopBench(model=model, user=emg_user), controls, jobs=jobs,
                              progress=lambda d, n: log(f"  loop trial {d}/{n}")
                              if d % 10 == 0 or d == n else None)
    log(f"  loop rows in {time.perf_counter() - t0:.0f} s")
    table = loop_table(loop)
    return {"config": {**asdict(config), "model": None if model is None else str(model),
                       "emg_user": asdict(emg_user)},
            "oracle": oracle.to_json()["table"], "loop": table,
            "comparisons": loop_comparisons(table),
            "oracle_trials": [asdict(t) for t in oracle.trials],
            "loop_trials": [r.as_dict() for r in loop]}


def print_rows(table: dict) -> None:
    from dexemg_cli.sim.stats import interval_text

    print("\n| condition | control | category | SR [95 %] | DR [95 %] | crush rate [95 %] |")
    print("|---|---|---|---:|---:|---:|")
    for name, conds in (*table["oracle"].items(), *table["loop"].items()):
        for cond, cells in conds.items():
            for cat, c in cells.items():
                if cat == "overall":
                    continue
                print(f"| {cond} | {name} | {cat} | "
                      f"{interval_text(c['successes'], c['trials'])} | "
                      f"{interval_text(c['drops'], c['grasps'])} | "
                      f"{interval_text(c['crushes'], c['trials'])} |")


def main() -> None:
    started = common.start()
    parser = common.parser(__doc__, "2 trials per margin probe, 1 trial per cell")
    parser.add_argument("--trials", type=int, default=4, help="trials per cell (default 4)")
    parser.add_argument("--margin-trials", type=int, default=8,
                        help="trials per condition of each margin probe (default 8)")
    parser.add_argument("--model", type=Path, default=None,
                        help="checkpoint: add the EMG loop rows")
    parser.add_argument("--latch", action="store_true", help="also the emg-closed+latch row")
    parser.add_argument("--effort", action="store_true",
                        help="also the emg-closed+effort row (the decoded grip effort mapped)")
    parser.add_argument("--torque-bound", action="store_true",
                        help="with --effort: also emg-closed+effort+bound (the effort's "
                        "grip-torque bound on)")
    parser.add_argument("--no-emg-loop", action="store_true",
                        help="with --model: the error replay only, no EMG loop rows (quick)")
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--no-margins", action="store_true")
    parser.add_argument("--no-rows", action="store_true")
    parser.add_argument("--emg-user", default=None, metavar="USER:SESSION",
                        help="whose EMG the loop rows decode (default 3:0, the held-out user)")
    args = common.parse(parser, {"margin_trials": 2, "trials": 1})
    if args.torque_bound and not args.effort:
        parser.error("--torque-bound needs --effort (it bounds the effort row's grip)")
    from dexemg_cli.sim.objects import FORCE_CATEGORIES, OBJECTS

    emg_user = common.emg_user(parser, args.emg_user)

    t0 = time.perf_counter()
    out: dict = {
        "objects": {o.name: {"category": o.category, "set": o.object_set,
                             "mass_kg": o.mass_kg, "crush_force_n": o.crush_force_n}
                    for o in OBJECTS if o.category in FORCE_CATEGORIES},
    }
    if not args.no_margins:
        log(f"margins, {args.margin_trials} trials per condition and variant")
        out["margins"] = {"fragile": probe("fragile", FRAGILE_VARIANTS, args.margin_trials),
                          "heavy": probe("heavy", HEAVY_VARIANTS, args.margin_trials)}
    if not args.no_rows:
        log(f"rows, {args.trials} trials per cell")
        out["rows"] = rows_table(args.trials, args.model, args.latch, args.jobs,
                                 not args.no_emg_loop, args.effort, args.torque_bound,
                                 emg_user=emg_user)
        print_rows(out["rows"])
    out["wall_s"] = time.perf_counter() - t0
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)),
                         out, started)


if __name__ == "__main__":
    main()
