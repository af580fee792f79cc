"""The glove row against the oracle, on wave22 and on an imported vendor-style hand.

Rows of the grasp-and-place table (same trial setups, seed 0):
- oracle: the operator's planned robot grasp (on an imported hand: its human intent retargeted
  onto that hand, on the oracle's timing);
- intent-replay: the operator's human intent retargeted by the real retargeter and replayed on
  the oracle's timing, no loop (how the "perfect decoder" figure of the grasp study was
  reached);
- glove: the operator's glove retargeted and streamed through the real teleop loop (safety
  layer, wrist calibration, the reacting operator with its retries), no EMG: the EMG rows'
  ceiling.

Every SR comes with its 95 % Wilson interval; glove and intent-replay are compared with the
oracle by Fisher's exact test (two-sided, p < 0.05).

    nice -n 10 .venv/bin/python benchmarks/sim/sim_glove.py               # 4 trials per cell
    nice -n 10 .venv/bin/python benchmarks/sim/sim_glove.py --trials 2 --conditions trained \
        --imported-trials 1
    nice -n 10 .venv/bin/python benchmarks/sim/sim_glove.py --model \
        sample_data/emg2pose-synthetic.pt   # + the EMG row on both hands
    nice -n 10 .venv/bin/python benchmarks/sim/sim_glove.py --glove-only --trials 10 \
        --conditions trained,unseen,novel --imported-trials 0 \
        --retarget-config benchmarks/sim/configs/wave22-manus-25.wrap_ramp.toml \
        --variant wrap_ramp     # the glove row alone, on another retarget config

`--retarget-config PATH` gives the glove row another retargeter (a TOML file or a shipped
config name; the operator's intent, the oracle and the scene stay as they are); `--glove-only`
skips the oracle and intent-replay rows; `--categories` restricts the categories. The glove
row's SR is also given per object (`glove_by_object`), with its 95 % interval.

Writes benchmarks/results/sim/sim_glove.json and sim_glove.md. The imported hand is wave22
tessellated into a mesh package (`hands.tessellate`) and imported (`dexemg hand import`) in a
temporary folder; its paths are not recorded.
"""

from __future__ import annotations

import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402
from dexemg_cli.sim.scripted import ScriptedController  # noqa: E402

ROOT = common.ROOT


def log(msg: str) -> None:
    print(f"[sim_glove {time.strftime('%H:%M:%S')}] {msg}", flush=True)


class IntentReplay(ScriptedController):
    """The operator's human intent retargeted onto the scene hand, replayed on the oracle's
    closure timing (open → closed → open)."""

    def __init__(self, hand: str, side: str = "right"):
        self.hand = hand
        self.side = side

    def fingers_for(self, category: str, trial: int):
        from dexemg_cli.sim.hand import sim_hand
        from dexemg_cli.sim.intent import operator_hand, retarget_plan

        target = sim_hand(self.hand, self.side)
        cache: dict = {}

        def source(script, t_s: float) -> np.ndarray:
            key = id(script)
            if key not in cache:
                names, plan_open, plan_closed = script.plan(target.joint_names)
                open_q, closed_q = retarget_plan(plan_open, plan_closed, names, target,
                                                 operator_hand(self.side))
                cache[key] = (open_q, closed_q)
            open_q, closed_q = cache[key]
            c = script.closure(t_s)
            return (1 - c) * open_q + c * closed_q

        return source

    def describe(self) -> dict:
        return {"kind": "human intent retargeted, oracle timing"}


def by_object(rows) -> dict:
    """condition → object → the glove row's successes, trials and SR with its 95 % interval
    (closed loop with retry), and each trial's outcome."""
    from dexemg_cli.sim.loop_spec import GLOVE
    from dexemg_cli.sim.stats import interval_text, wilson_interval

    out: dict = {}
    for r in rows:
        t = r.result
        if t.controller != GLOVE:
            continue
        cell = out.setdefault(t.condition, {}).setdefault(
            t.object_name, {"successes": 0, "trials": 0, "outcomes": []})
        cell["successes"] += int(t.success)
        cell["trials"] += 1
        cell["outcomes"].append(t.outcome)
    for cells in out.values():
        for cell in cells.values():
            lo, hi = wilson_interval(cell["successes"], cell["trials"])
            cell["sr"] = cell["successes"] / cell["trials"]
            cell["ci95"] = [lo, hi]
            cell["text"] = interval_text(cell["successes"], cell["trials"])
    return out


def run_table(hand: str, trials: int, conditions: tuple[str, ...], jobs: int,
              model: str | None = None, categories: tuple[str, ...] | None = None,
              retarget_config: str | None = None, glove_only: bool = False) -> dict:
    from dexemg_cli.sim.bench import BenchConfig, BenchResult, run_benchmark
    from dexemg_cli.sim.bench_report import markdown
    from dexemg_cli.sim.loop_control import run_loop_benchmark
    from dexemg_cli.sim.loop_spec import GLOVE, LoopBench
    from dexemg_cli.sim.loop_tables import loop_table
    from dexemg_cli.sim.objects import PUBLISHED_CATEGORIES
    from dexemg_cli.sim.scripted import Oracle

    config = BenchConfig(trials=trials, conditions=conditions, hand=hand,
                         categories=categories or PUBLISHED_CATEGORIES)
    controllers: dict = {} if glove_only else {"oracle": Oracle()}
    if hand == "wave22" and not glove_only:  # on another hand the oracle is the intent
        controllers["intent-replay"] = IntentReplay(hand)
    t0 = time.perf_counter()
    result = run_benchmark(config, controllers) if controllers else BenchResult(config)
    oracle_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    c0 = time.process_time()
    controls = (GLOVE,) if model is None else (GLOVE, "emg-closed")
    spec = LoopBench(hand=hand, model=model, retarget_config=retarget_config)
    rows = run_loop_benchmark(config, spec, controls, jobs=jobs)
    glove_s = time.perf_counter() - t0
    result.trials.extend(r.result for r in rows)
    md = markdown(result)
    print(md)
    payload = result.to_json()
    payload["config"]["hand"] = "wave22" if hand == "wave22" else "imported tessellated wave22"
    payload["loop_table"] = loop_table(rows)
    payload["glove_by_object"] = by_object(rows)
    payload["retarget_config"] = (common.project_path(retarget_config)
                                  if retarget_config and Path(retarget_config).is_file()
                                  else retarget_config)
    payload["loop_trials"] = [r.as_dict() for r in rows]
    payload["wall_s"] = {"oracle_rows": oracle_s, "glove_row": glove_s,
                         "glove_cpu_s": time.process_time() - c0}
    payload["markdown"] = md
    return payload


def main() -> None:
    started = common.start()
    parser = common.parser(__doc__, "1 trial per cell on wave22, no imported hand")
    parser.add_argument("--trials", type=int, default=4, help="trials per cell on wave22")
    parser.add_argument("--conditions", default="trained")
    parser.add_argument("--categories", default="",
                        help="comma-separated categories (default: the published five)")
    parser.add_argument("--retarget-config", default=None, metavar="PATH",
                        help="the glove row's retarget config (a TOML file or a shipped name; "
                        "default: the hand's own)")
    parser.add_argument("--glove-only", action="store_true",
                        help="the glove row alone (no oracle or intent-replay rows)")
    parser.add_argument("--imported-trials", type=int, default=2,
                        help="trials per cell on the imported hand (0: skip it)")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes for the glove")
    parser.add_argument("--model", default=None,
                        help="also the EMG row (emg-closed: EMG decoded by this checkpoint "
                        "through the teleop loop) on both hands; the tessellated wave22 package "
                        "has wave22's fingerprint, so a wave22 model runs on it")
    args = common.parse(parser, {"trials": 1, "imported_trials": 0})
    conditions = tuple(c for c in args.conditions.split(",") if c)
    categories = tuple(c for c in args.categories.split(",") if c) or None
    retarget_config = args.retarget_config
    if retarget_config is not None and Path(retarget_config).is_file():
        retarget_config = str(Path(retarget_config).resolve())
    out = {"machine": {"platform": platform.platform(), "python": platform.python_version(),
                       "cpus": os.cpu_count()},
           "command": "benchmarks/sim/sim_glove.py " + " ".join(
               f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items())}
    log(f"wave22, {args.trials} trials per cell, {', '.join(conditions)}")
    out["wave22"] = run_table("wave22", args.trials, conditions, args.jobs, args.model,
                              categories, retarget_config, args.glove_only)
    if args.imported_trials:
        from dexemg_cli.hands import wave22
        from dexemg_cli.hands.imported import import_hand
        from dexemg_cli.hands.tessellate import write_mesh_package

        with tempfile.TemporaryDirectory(prefix="dexemg-simglove-") as tmp:
            urdf = write_mesh_package(wave22.spec("right"), Path(tmp) / "vendor")
            hand_dir = Path(tmp) / "hand"
            import_hand(urdf, hand_dir, samples=500)
            log(f"imported tessellated wave22, {args.imported_trials} trials per cell")
            out["imported"] = run_table(str(hand_dir), args.imported_trials, conditions,
                                        args.jobs, args.model, categories, None,
                                        args.glove_only)
    variant = common.default_variant(args)
    common.write_results(common.results_path(__file__, variant=variant), out, started)
    md = "\n".join(f"## {name}\n\n{out[name]['markdown']}" for name in ("wave22", "imported")
                   if name in out)
    common.write_text(common.results_path(__file__, variant=variant, suffix=".md"), md)



if __name__ == "__main__":
    main()
