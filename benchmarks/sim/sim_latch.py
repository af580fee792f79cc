"""The teleop grasp latch: its thresholds measured on decoded holds, and its effect measured.

1. thresholds: EMG in the loop, open loop, latch off, with the model (default the shipped
   sample EMG2Pose) on the grasp table's trained objects: per finger, the commanded flexion
   (mean of its flexion joints, `teleop.flexion.flexion_groups`) while the hand holds the object
   (lift, transport) against free motion (reach, approach, retreat, settle); percentiles of
   each, and how long free motion stays above each candidate threshold (the run a brief
   spike makes, which `engage_s` must outlast).
2. on/off: the grasp table (trained / unseen / novel) with EMG in the closed loop, latch off
   (`emg-closed`) and on (`emg-closed+latch`), on the same trials: SR one-shot and with retry
   with 95 % Wilson intervals, DR, and Fisher's exact test latch on vs off per condition.

    nice -n 10 .venv/bin/python benchmarks/sim/sim_latch.py --trials 4 --jobs 1
    nice -n 10 .venv/bin/python benchmarks/sim/sim_latch.py --quick     # 1 trial each

Writes benchmarks/results/sim/sim_latch.json (sim_latch.quick.json with --quick). Every number
is measured in this run.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

HOLD_PHASES = ("lift", "transport")
FREE_PHASES = ("reach", "approach", "retreat", "settle")
CANDIDATES_RAD = (0.4, 0.6, 0.8, 1.0)


def log(msg: str) -> None:
    print(f"[sim_latch {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def longest_run_s(above: np.ndarray, dt_s: float) -> float:
    """Longest run of True in `above` (s)."""
    best = run = 0
    for a in above:
        run = run + 1 if a else 0
        best = max(best, run)
    return best * dt_s


def decoded_flexion(model: Path, trials: int) -> dict:
    """Per finger: commanded flexion during holds and during free motion (open loop)."""
    from dexemg_cli.sim import bench
    from dexemg_cli.sim.loop_spec import LoopBench, control_spec
    from dexemg_cli.sim.loop_trial import run_loop_trial
    from dexemg_cli.teleop.flexion import flexion_groups

    config = bench.BenchConfig(trials=trials, conditions=("trained",))
    spec = control_spec(LoopBench(model=model), "emg-open")
    samples: dict[str, dict[str, list[float]]] = {}
    free_runs: dict[str, dict[float, float]] = {}
    dt_s = []
    for cat in config.categories:
        for k in range(trials):
            setup = bench.trial_setup(config, "trained", cat, k)
            rows: list[tuple[float, np.ndarray]] = []

            def tick(scene, t_s, rows=rows):
                ids = [scene.actuator_ids[n] for n in scene.joint_names]
                rows.append((t_s, np.asarray(scene.data.ctrl[ids]).copy()))

            run_loop_trial(setup, spec, "emg-open", on_tick=tick)
            scene = bench.build_trial_scene(setup)
            script = bench.script_for(setup, scene)
            groups = flexion_groups(scene.joint_names)
            t = np.array([r[0] for r in rows])
            q = np.stack([r[1] for r in rows])
            dt_s.append(float(np.median(np.diff(t))))
            phase = np.array([script.phase_names[script.phase_at(x)[0]] if x >= 0 else "lead-in"
                              for x in t])
            for finger, idx in groups.items():
                flex = q[:, idx].mean(axis=1)
                cell = samples.setdefault(finger, {"hold": [], "free": []})
                cell["hold"] += flex[np.isin(phase, HOLD_PHASES)].tolist()
                free = np.isin(phase, FREE_PHASES)
                cell["free"] += flex[free].tolist()
                runs = free_runs.setdefault(finger, {c: 0.0 for c in CANDIDATES_RAD})
                for c in CANDIDATES_RAD:
                    runs[c] = max(runs[c], longest_run_s(free & (flex > c), dt_s[-1]))
            log(f"  decoded {cat} trial {k}")
    out = {}
    for finger, cell in samples.items():
        hold, free = np.array(cell["hold"]), np.array(cell["free"])
        out[finger] = {
            "hold_percentiles_rad": {p: float(np.percentile(hold, p)) for p in (5, 10, 25, 50)},
            "free_percentiles_rad": {p: float(np.percentile(free, p)) for p in (50, 90, 95, 99)},
            "hold_share_above": {str(c): float(np.mean(hold > c)) for c in CANDIDATES_RAD},
            "free_share_above": {str(c): float(np.mean(free > c)) for c in CANDIDATES_RAD},
            "free_longest_run_above_s": {str(c): v for c, v in free_runs[finger].items()},
        }
    return {"trials_per_category": trials, "tick_s": float(np.median(dt_s)), "fingers": out}


def on_off(model: Path, trials: int, jobs: int) -> dict:
    """emg-closed with the latch off and on, on the same grasp-table trials."""
    from dexemg_cli.sim import bench
    from dexemg_cli.sim.loop_control import run_loop_benchmark
    from dexemg_cli.sim.loop_spec import LATCH, LoopBench
    from dexemg_cli.sim.loop_tables import loop_table
    from dexemg_cli.sim.stats import fisher_p, interval_text
    from dexemg_cli.teleop.config import LatchConfig

    config = bench.BenchConfig(trials=trials)
    controls = ("emg-closed", "emg-closed" + LATCH)
    t0 = time.perf_counter()
    rows = run_loop_benchmark(config, LoopBench(model=model), controls, jobs=jobs,
                              progress=lambda d, n: log(f"  loop trial {d}/{n}")
                              if d % 10 == 0 or d == n else None)
    wall_s = time.perf_counter() - t0
    table = loop_table(rows)
    tests = {}
    print("\n| condition | control | one-shot SR | with-retry SR | DR | attempts |")
    print("|---|---|---:|---:|---:|---:|")
    for cond in config.conditions:
        for control in controls:
            c = table[control][cond]["overall"]
            print(f"| {cond} | {control} | {interval_text(c['one_shot_successes'], c['trials'])}"
                  f" | {interval_text(c['successes'], c['trials'])} | {c['dr']:.0%} | "
                  f"{c['attempts_mean']:.2f} |")
        off, on = (table[c][cond]["overall"] for c in controls)
        tests[cond] = {key: fisher_p(on[key], on["trials"], off[key], off["trials"])
                       for key in ("one_shot_successes", "successes")}
    latch_stats = [r.teleop.latch for r in rows if r.result.controller.endswith(LATCH)]
    return {"trials_per_cell": trials, "jobs": jobs, "wall_s": wall_s,
            "latch_config": LatchConfig(enabled=True).__dict__, "table": table,
            "latch_vs_off_fisher_p": tests,
            "latch_stats": [s for s in latch_stats if s is not None],
            "trials": [r.as_dict() for r in rows]}


def main() -> None:
    started = common.start()
    parser = common.parser(__doc__, "1 open-loop trial per trained category, 1 trial per cell")
    parser.add_argument("--model", type=Path,
                        default=common.ROOT / "sample_data" / "emg2pose-synthetic.pt")
    parser.add_argument("--threshold-trials", type=int, default=2,
                        help="open-loop trials per trained category for the thresholds")
    parser.add_argument("--trials", type=int, default=4, help="trials per cell, on/off table")
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--no-thresholds", action="store_true")
    parser.add_argument("--no-table", action="store_true")
    args = common.parse(parser, {"threshold_trials": 1, "trials": 1})
    model = args.model.resolve()
    t0 = time.perf_counter()
    out: dict = {"model": common.project_path(model)}
    if not args.no_thresholds:
        log(f"decoded flexion, {args.threshold_trials} open-loop trials per trained category")
        out["thresholds"] = decoded_flexion(model, args.threshold_trials)
        for finger, f in out["thresholds"]["fingers"].items():
            log(f"  {finger}: hold p10 {f['hold_percentiles_rad'][10]:.2f} rad, free p95 "
                f"{f['free_percentiles_rad'][95]:.2f} rad, free runs above "
                + ", ".join(f"{c}: {v:.2f} s" for c, v in f["free_longest_run_above_s"].items()))
    if not args.no_table:
        log(f"latch on/off, closed loop, {args.trials} trials per cell")
        out["on_off"] = on_off(model, args.trials, args.jobs)
    out["wall_s"] = time.perf_counter() - t0
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)),
                         out, started)


if __name__ == "__main__":
    main()
