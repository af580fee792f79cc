"""The oracle's outcome on every trial of chosen grasp-benchmark cells, with the MuJoCo in use.

The oracle rows are the benchmark's physics check, so any change in them needs a cause. Run this
under two MuJoCo builds (or two checkouts) and compare the per-trial outcome strings: identical
strings mean the physics and the trial plans agree trial by trial.

    .venv/bin/python benchmarks/sim/sim_oracle_cells.py                       # the default cells
    .venv/bin/python benchmarks/sim/sim_oracle_cells.py --cell unseen:irregular --cell novel:tiny
    # another MuJoCo beside the project's, without touching the venv:
    .venv/bin/pip install --no-deps --target /tmp/mj3 mujoco==3.17.0
    PYTHONPATH=/tmp/mj3:src .venv/bin/python benchmarks/sim/sim_oracle_cells.py --variant mujoco3.17
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

ROOT = common.ROOT
if str(ROOT / "src") not in sys.path:
    sys.path.append(str(ROOT / "src"))

DEFAULT_CELLS = ("unseen:irregular", "novel:tiny")


def run_cell(condition: str, category: str, trials: int, seed: int) -> str:
    """'1' for each placed trial, '0' for each other outcome, in trial order."""
    from dexemg_cli.sim.bench import BenchConfig, run_trial, trial_setup

    config = BenchConfig(seed=seed)
    return "".join("1" if run_trial(trial_setup(config, condition, category, k)).outcome
                   == "success" else "0" for k in range(trials))


def main() -> None:
    import mujoco

    started = common.start()
    ap = common.parser(__doc__, "2 trials per cell")
    ap.add_argument("--cell", action="append", help="CONDITION:CATEGORY (repeatable)")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    args = common.parse(ap, {"trials": 2})
    cells = {}
    for cell in args.cell or DEFAULT_CELLS:
        condition, _, category = cell.partition(":")
        outcomes = run_cell(condition, category, args.trials, args.seed)
        cells[cell] = {"successes": outcomes.count("1"), "outcomes": outcomes}
        print(f"mujoco {mujoco.__version__}  {cell:20s} {outcomes.count('1'):3d}/{args.trials}  "
              f"{outcomes}", flush=True)
    # --variant names another MuJoCo build's run (e.g. mujoco3.17)
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)),
                         {"mujoco": mujoco.__version__, "trials": args.trials,
                          "seed": args.seed, "cells": cells}, started)



if __name__ == "__main__":
    main()
