"""Grasp discrimination of the EMG loop rows of a stored grasp table.

How far apart the teleop loop holds two grasp categories, as a share of how far apart their
plans are: per loop control and condition, the mean commanded hold posture of each category
(first-attempt lift and transport) against the mean planned one
(`evaluate.metrics.posture_discrimination`). `sim_bench.py` writes the same figures into
every new table (`loop.grasp_discrimination`); this script reads them off the per-trial hold
postures of a table written before it did (`sim.loop_tables.hold_discrimination`, the
loop report's own grouping), so the trials need not be rerun.

    .venv/bin/python benchmarks/sim/loop_discrimination.py      # the retrained_wrap table
    .venv/bin/python benchmarks/sim/loop_discrimination.py --table OTHER.json --variant NAME

Writes benchmarks/results/sim/loop_discrimination[.VARIANT].json.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

DEFAULT_TABLE = common.RESULTS / "sim" / "sim_bench.retrained_wrap.json"


def markdown(discrimination: dict) -> str:
    """One row per control and condition: mean and smallest share over the category pairs,
    and the mean aligned share (the part of the separation that points the plans' way)."""
    lines = ["| condition | control | mean share | min share | mean aligned share | pairs |",
             "|---|---|---:|---:|---:|---:|"]
    for control, conds in discrimination.items():
        for cond, d in conds.items():
            pairs = d["pairs"].values()
            if not pairs:
                continue
            aligned = float(np.mean([p["aligned_share"] for p in pairs]))
            lines.append(f"| {cond} | {control} | {d['mean_share']:.2f} | {d['min_share']:.2f} "
                         f"| {aligned:.2f} | {len(pairs)} |")
    return "\n".join(lines)


def main() -> None:
    started = common.start()
    parser = common.parser(__doc__, "the same run (it reads a stored table: seconds)")
    parser.add_argument("--table", type=Path, default=DEFAULT_TABLE,
                        help="a sim_bench.py results file with EMG loop rows (default: "
                             f"{common.project_path(DEFAULT_TABLE)})")
    args = common.parse(parser)
    if not args.table.is_file():
        raise SystemExit(f"--table {args.table}: no such file")
    table = json.loads(args.table.read_text())
    trials = (table.get("loop") or {}).get("trials") or []
    if not any(t.get("hold_posture_rad") for t in trials):
        raise SystemExit(f"{args.table}: no loop trial with a hold posture (rerun sim_bench.py)")
    from dexemg_cli.sim.loop_tables import hold_discrimination

    discrimination = hold_discrimination(
        (t["controller"], t["condition"], t["category"], t["hold_posture_rad"],
         t["hold_plan_rad"]) for t in trials if t.get("hold_posture_rad"))
    print(markdown(discrimination))
    print()
    source = table.get("provenance") or {}
    common.write_results(
        common.results_path(__file__, variant=common.default_variant(args)),
        {"table": common.project_path(args.table), "table_commit": source.get("commit"),
         "loop_model": (table.get("loop") or {}).get("model"),
         "trials": len(trials), "grasp_discrimination": discrimination}, started)


if __name__ == "__main__":
    main()
