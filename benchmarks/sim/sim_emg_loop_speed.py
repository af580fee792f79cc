"""Speed of EMG in the loop: simulated seconds per wall second and per CPU second.

One closed-loop trial per category (trained objects, trial 1) through the teleop loop, and
the oracle trial of the same setup as the baseline measured in the same run. CPU time
(`time.process_time`, all threads of this process) makes the figure comparable on a shared
machine, where wall time depends on what else runs.

    .venv/bin/python benchmarks/sim/sim_emg_loop_speed.py [--model CKPT] [--threads 1]

Writes benchmarks/results/sim/sim_emg_loop_speed.json.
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
from benchmarks.common import project_path  # noqa: E402

ROOT = common.ROOT
TARGET_X = 5.0


def main() -> None:
    started = common.start()
    parser = common.parser(__doc__, "two categories (cylinder, sphere)")
    parser.add_argument("--model", type=Path,
                        default=ROOT / "sample_data" / "emg2pose-synthetic.pt")
    args = common.parse(parser)

    from dexemg_cli.sim import bench
    from dexemg_cli.sim.loop_spec import LoopBench
    from dexemg_cli.sim.loop_trial import run_loop_trial
    from dexemg_cli.sim.objects import CATEGORIES

    spec = LoopBench(model=args.model)
    warm = bench.trial_setup(bench.BenchConfig(), "trained", "cylinder", 0)
    run_loop_trial(warm, spec)  # imports, caches (retargeter, intent fits) out of the timing
    rows = {}
    for category in ("cylinder", "sphere") if args.quick else CATEGORIES:
        setup = bench.trial_setup(bench.BenchConfig(), "trained", category, 1)
        w0, c0 = time.perf_counter(), time.process_time()
        oracle = bench.run_trial(setup)
        oracle_wall, oracle_cpu = time.perf_counter() - w0, time.process_time() - c0
        w0 = time.perf_counter()
        loop = run_loop_trial(setup, spec)
        wall = time.perf_counter() - w0
        sim_s = loop.result.sim_time_s
        rows[category] = {
            "outcome": loop.result.outcome, "sim_s": sim_s, "wall_s": wall,
            "cpu_s": loop.cpu_time_s, "x_realtime_wall": sim_s / wall,
            "x_realtime_cpu": sim_s / loop.cpu_time_s,
            "oracle_x_realtime_cpu": oracle.sim_time_s / oracle_cpu,
            "oracle_x_realtime_wall": oracle.sim_time_s / oracle_wall,
            "tick_ms_p50": loop.teleop.tick_ms_p50,
            "update_ms_p50": loop.teleop.update_ms_p50,
        }
        r = rows[category]
        print(f"{category:11s} loop {r['x_realtime_cpu']:5.1f}x per CPU s "
              f"({r['x_realtime_wall']:4.1f}x wall)  oracle {r['oracle_x_realtime_cpu']:5.1f}x "
              f"per CPU s  tick p50 {r['tick_ms_p50']:.2f} ms", flush=True)
    sim = sum(r["sim_s"] for r in rows.values())
    summary = {
        "x_realtime_cpu": sim / sum(r["cpu_s"] for r in rows.values()),
        "x_realtime_wall": sim / sum(r["wall_s"] for r in rows.values()),
        "target_x": TARGET_X,
        "load_average_1min": os.getloadavg()[0],
    }
    print(json.dumps(summary))
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)),
                         {"machine": {"platform": platform.platform(), "cpus": os.cpu_count()},
                          "model": project_path(args.model), "summary": summary,
                          "trials": rows}, started)



if __name__ == "__main__":
    main()
