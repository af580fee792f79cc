"""The teleop collision projector's QP backend: DAQP (the default) against OSQP through the
same qpsolvers interface, on one stream of random joint commands (≈70 % of them put fingers
through each other), measured in the same run.

    .venv/bin/python benchmarks/teleop/teleop_projector.py [--poses N]

Reports per solver: time per `project` call that needed the QP (median, p99), commands the
QP could not clear (the previous pose was kept: `fallbacks`), QP solves that reported no
solution, and the median distance from the command to the projected pose. Writes
benchmarks/results/teleop/teleop_projector.json.
"""

from __future__ import annotations

import os
import platform
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from dexemg_cli.hands import wave22
from dexemg_cli.teleop.projector import SafetyProjector

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402


def measure(solver: str, poses: np.ndarray) -> dict:
    p = SafetyProjector("wave22", "right", solver=solver)
    prev = np.zeros(poses.shape[1])
    times, moved = [], []
    for q in poses:
        before = p.projections
        t0 = time.perf_counter()
        out, _ = p.project(q, prev)
        dt = time.perf_counter() - t0
        if p.projections > before:
            times.append(dt)
            moved.append(float(np.abs(out - q).max()))
        assert p.distance_m(out) >= 0.0
        prev = out
    t = np.array(times) * 1e3
    return {"projections": p.projections, "fallbacks": p.fallbacks,
            "qp_failures": p.qp_failures, "ms_p50": round(float(np.median(t)), 3),
            "ms_p99": round(float(np.percentile(t, 99)), 3),
            "moved_rad_p50": round(float(np.median(moved)), 4)}


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "100 poses")
    ap.add_argument("--poses", type=int, default=300)
    args = common.parse(ap, {"poses": 100})
    lower, upper = wave22.joint_limits("right")
    poses = np.random.default_rng(0).uniform(lower, upper, (args.poses, len(lower)))
    warnings.simplefilter("ignore")  # OSQP warns at its iteration limit; counted instead
    results = {s: measure(s, poses) for s in ("daqp", "osqp")}
    ratio = results["osqp"]["ms_p50"] / results["daqp"]["ms_p50"]
    print(f"{'solver':<8}{'proj':>6}{'fallback':>10}{'qp fail':>9}{'p50 ms':>9}{'p99 ms':>9}")
    for s, r in results.items():
        print(f"{s:<8}{r['projections']:>6}{r['fallbacks']:>10}{r['qp_failures']:>9}"
              f"{r['ms_p50']:>9.3f}{r['ms_p99']:>9.3f}")
    print(f"osqp / daqp median time: {ratio:.2f}x")
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)), {
        "poses": args.poses, "results": results, "osqp_over_daqp_p50": round(ratio, 2),
        "machine": platform.processor() or platform.machine(),
        "cores": len(os.sched_getaffinity(0)), "python": sys.version.split()[0],
        "load_avg": os.getloadavg()[0],
    }, started, indent=1)



if __name__ == "__main__":
    main()
