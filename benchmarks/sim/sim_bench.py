"""Simulation speed and the grasp-and-place table.

1. speed: one oracle trial per category; physics-only speed (simulated seconds per wall second
   spent in mj_step) and whole-trial speed (including building the scene and planning).
2. the benchmark table (trained / unseen / novel × five categories, SR with its 95 % Wilson
   interval and DR) for the oracle, the glove (the operator's glove retargeted through the
   teleop loop, no EMG) and EMG control beside them; rows that differ from the oracle (†) or
   the glove (‡) by Fisher's exact test are marked.
3. the long-horizon packaging and wiping tables (Grasp / Execution / One-shot / With-retry),
   written to sim_packaging.json and sim_wiping.json.

    .venv/bin/python benchmarks/sim/sim_bench.py                      # oracle, 20 trials per cell
    .venv/bin/python benchmarks/sim/sim_bench.py --model run/best.pt  # oracle and EMG
    .venv/bin/python benchmarks/sim/sim_bench.py --train 300      # train EMG2Pose for 300 s first
    .venv/bin/python benchmarks/sim/sim_bench.py --quick              # 4 trials per cell (smoke)
    .venv/bin/python benchmarks/sim/sim_bench.py --only grasp --latch  # + emg-*+latch rows
    .venv/bin/python benchmarks/sim/sim_bench.py --only grasp --categories all  # + fragile, heavy

Prints the tables and writes benchmarks/results/sim/sim_bench.json (the variant
sim_bench.quick.json with --quick; `latch` / `categories` join the variant with --latch /
--categories, so neither overwrites the main table) plus sim_bench.md / sim_bench.png beside
it. Every number is measured in this run.
"""

from __future__ import annotations

import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402
from benchmarks.sim.loop_discrimination import markdown as discrimination_markdown  # noqa: E402

if TYPE_CHECKING:
    from dexemg_cli.sim.reaction import ReactionConfig

ROOT = common.ROOT
SPEED_TARGET_X = 10.0
ORACLE_TARGET_SR = 0.90
EMG_TARGET_SR = 0.76


def log(msg: str) -> None:
    print(f"[sim_bench {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def measure_speed(categories: tuple[str, ...]) -> dict:
    """Physics-only and whole-trial speed of one oracle trial per category."""
    import mujoco

    from dexemg_cli.sim import bench

    rows = {}
    for category in categories:
        setup = bench.trial_setup(bench.BenchConfig(), "trained", category, 0)
        step_wall = [0.0]
        original = mujoco.mj_step

        def timed_step(model, data, nstep=1, _orig=original, _acc=step_wall):
            t0 = time.perf_counter()
            _orig(model, data, nstep=nstep)
            _acc[0] += time.perf_counter() - t0

        mujoco.mj_step = timed_step
        try:
            result = bench.run_trial(setup)
        finally:
            mujoco.mj_step = original
        rows[category] = {
            "object": result.object_name,
            "outcome": result.outcome,
            "sim_s": result.sim_time_s,
            "physics_x_realtime": result.sim_time_s / step_wall[0],
            "trial_x_realtime": result.sim_time_s / result.wall_time_s,
        }
    return rows


def train_model(folder: Path, budget_s: float, kind: str = "emg2pose") -> Path:
    """Synthesise the benchmark preset's train split (users 0-2, sessions 0-2, 120 s each, the
    data the accuracy benchmark trains on), retarget it and train `kind` (EMG2Pose for
    `budget_s` seconds, or the ridge baseline). EMG control then runs on session 3 of user 0
    (that preset's held-out session of a training user), which training never sees."""
    from dexemg_cli.retarget.pipeline import retarget_session
    from dexemg_cli.session import SessionWriter
    from dexemg_cli.synth import generate, session_metadata
    from dexemg_cli.synth.preset import preset_configs
    from dexemg_cli.train.config import TrainConfig
    from dexemg_cli.train.loop import train

    inputs = []
    for entry, cfg in preset_configs():
        if entry.split != "train":
            continue
        raw = folder / f"u{entry.user}_s{entry.session}.mcap"
        with SessionWriter(raw, metadata=session_metadata(cfg), force=True) as w:
            generate(cfg, w)
        labelled = folder / f"u{entry.user}_s{entry.session}.retargeted.mcap"
        retarget_session(raw, labelled, force=True)
        inputs.append(labelled)
        log(f"session u{entry.user} s{entry.session} ready")
    result = train(inputs, folder / f"run_{kind}", TrainConfig(), kind=kind, device="cpu",
                   time_budget_s=budget_s if kind == "emg2pose" else None)
    return Path(result.best_path)


def run_task_table(task: str, controllers: dict, trials: int, seed: int, run: common.Run,
                   variant: str | None,
                   emg_info: dict | None) -> None:
    """A long-horizon task (packaging or wiping): Grasp / Execution / One-shot / With-retry."""
    from dexemg_cli.sim.stats import interval_text
    from dexemg_cli.sim.tasks import run_task

    log(f"{task}, {trials} trials per controller")
    result = run_task(task, trials, controllers, seed)
    print()
    print("| task | control | Grasp | Execution | One-shot SR | With-retry SR |")
    print("|---|---|---:|---:|---:|---:|")
    for name, row in result["table"].items():
        n = row["trials"]
        print(f"| {task} | {name} | " + " | ".join(
            f"{row[k]}/{n} {interval_text(row[k], n)}"
            for k in ("grasp", "execution", "one_shot", "with_retry")) + " |")
    print()
    log(f"  {task} speed {result['speed_x_realtime']:.1f}x real time (whole trials)")
    if emg_info:
        result["emg"] = emg_info
    common.write_results(common.results_path(__file__, f"sim_{task}", variant), result, run)


def run_loop_task_table(task: str, trials: int, model: Path | None,
                        reaction: ReactionConfig, seed: int,
                        run: common.Run, variant: str | None, effort: bool,
                        emg_user, glove: bool, torque_bound: bool = False,
                        ensemble: tuple[Path, ...] = (),
                        retarget_config: str | None = None) -> None:
    """A long-horizon task through the teleop loop (the glove row when `glove`, then emg-open
    and emg-closed unless `model` is None): Grasp / Execution / One-shot / With-retry, on the
    trials (objects, placements) of the oracle's table. `retarget_config`: the glove row's
    retargeter (default: the hand's)."""
    from dexemg_cli.sim.loop_control import run_loop_task
    from dexemg_cli.sim.loop_spec import LoopBench
    from dexemg_cli.sim.stats import interval_text

    log(f"{task} through the teleop loop, {trials} trials per control, model {model}")
    spec = LoopBench(model=model, reaction=reaction,
                     effort=effort, user=emg_user, torque_bound=torque_bound, ensemble=ensemble,
                     retarget_config=retarget_config)
    out = run_loop_task(task, trials, spec, seed, glove=glove)  # records glove_retarget_config
    table = out["table"]
    print()
    print("| task | control | Grasp | Execution | One-shot SR | With-retry SR |")
    print("|---|---|---:|---:|---:|---:|")
    for name, row in table.items():
        n = row["trials"]
        print(f"| {task} | {name} | " + " | ".join(
            f"{row[k]}/{n} {interval_text(row[k], n)}"
            for k in ("grasp", "execution", "one_shot", "with_retry")) + " |")
    print()
    common.write_results(common.results_path(__file__, f"sim_{task}_loop", variant), out, run)
    log(f"{task} loop {out['x_realtime']:.1f}x real time")


def run_loop_rows(result, config, model: Path, trials: int, reaction: ReactionConfig,
                  jobs: int, glove: bool, effort: bool, latch: bool,
                  emg_user, torque_bound: bool = False, ensemble: tuple[Path, ...] = (),
                  only_controls: tuple[str, ...] = (),
                  retarget_config: str | None = None) -> dict:
    """The teleop-loop rows on the same trial setups as the other rows: the glove (the
    operator's glove retargeted, no EMG: the EMG rows' ceiling) and EMG in the loop (emg-open,
    emg-closed). Their final-attempt results join `result`; returns the one-shot / with-retry
    table (SR with 95 % Wilson intervals, EMG rows tested against the glove) and every trial's
    teleop statistics. effort: also emg-closed+effort (the decoded grip effort mapped onto the
    command); latch: the EMG rows also with the teleop grasp latch on (`emg-open+latch`,
    `emg-closed+latch`, ...)."""
    from dataclasses import asdict, replace

    from dexemg_cli.sim.loop_control import run_loop_benchmark
    from dexemg_cli.sim.loop_spec import GLOVE, LATCH, LoopBench, emg_controls
    from dexemg_cli.sim.loop_tables import loop_report
    from dexemg_cli.sim.stats import interval_text

    spec = LoopBench(model=model, reaction=reaction, effort=effort,
                     user=emg_user, torque_bound=torque_bound, ensemble=ensemble,
                     retarget_config=retarget_config)
    log(f"EMG in the loop from {model}: user {spec.user.user} session {spec.user.session}, "
        f"delay {reaction.visuomotor_delay_s:.2f} s, {reaction.retries} retries, "
        f"{trials} trials per cell{'' if reaction.aim_set_down else ', set-down not aimed'}")
    t0 = time.perf_counter()
    controls = (((GLOVE,) if glove else ()) + emg_controls(spec)
                + (tuple(c + LATCH for c in emg_controls(spec)) if latch else ()))
    if only_controls:
        unknown = [c for c in only_controls if c not in controls]
        if unknown:
            raise SystemExit(f"--loop-controls: {unknown[0]!r} is not a row of this run "
                             f"(rows: {', '.join(controls)})")
        controls = tuple(only_controls)
    rows = run_loop_benchmark(
        replace(config, trials=trials), spec, controls,
        progress=lambda d, n: log(f"  loop trial {d}/{n}") if d % 10 == 0 or d == n else None,
        jobs=jobs)
    wall_s = time.perf_counter() - t0
    result.trials.extend(r.result for r in rows)
    report = loop_report(rows)
    table = report["table"]
    print()
    print("| condition | control | one-shot SR | with-retry SR | one-shot DR | DR | attempts "
          "| corrections |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for control, conds in table.items():
        for cond, cells in conds.items():
            c = cells["overall"]
            print(f"| {cond} | {control} | "
                  f"{interval_text(c['one_shot_successes'], c['trials'])} | "
                  f"{interval_text(c['successes'], c['trials'])} | "
                  f"{c['one_shot_dr']:.0%} | {c['dr']:.0%} | {c['attempts_mean']:.2f} | "
                  f"{c['corrections'] / c['trials']:.2f} |")
    print()
    print(discrimination_markdown(report["grasp_discrimination"]))
    sim_s = sum(r.result.sim_time_s for r in rows)
    cpu_s = sum(r.cpu_time_s for r in rows)
    summary = (f"{report['summary']}, {sim_s / wall_s:.1f}x real time (wall), "
               f"{sim_s / cpu_s:.1f}x per CPU second")
    print()
    log(summary)
    return {"model": str(model), "emg_user": asdict(spec.user),
            "reaction": asdict(spec.reaction), "trials_per_cell": trials, "jobs": jobs,
            "wall_s": wall_s,
            "x_realtime": sim_s / wall_s,
            "x_realtime_cpu": sim_s / cpu_s, **report, "summary": summary,
            **({"glove_retarget_config": common.project_path(retarget_config)}
               if retarget_config is not None else {})}


def main() -> None:
    started = common.start()
    parser = common.parser(__doc__, "4 trials per cell")
    parser.add_argument("--trials", type=int, default=None, help="trials per cell (default 20)")
    parser.add_argument("--model", type=Path, default=None, help="checkpoint for EMG control")
    parser.add_argument("--train", type=float, default=None, metavar="SECONDS",
                        help="train an EMG2Pose checkpoint for SECONDS first (no --model)")
    parser.add_argument("--train-kind", default="emg2pose", choices=("emg2pose", "ridge"),
                        help="what --train fits (ridge: the RMS-feature baseline, seconds)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-loop", action="store_true",
                        help="skip the EMG-in-the-loop rows (emg-open, emg-closed)")
    parser.add_argument("--no-glove", action="store_true",
                        help="skip the glove row (the operator's glove through the loop), "
                        "on the grasp table and the long-horizon tasks")
    parser.add_argument("--loop-trials", type=int, default=None,
                        help="trials per cell for the EMG-in-the-loop rows (default --trials)")
    parser.add_argument("--delay", type=float, default=0.25,
                        help="the closed-loop operator's visuomotor delay (s)")
    parser.add_argument("--retries", type=int, default=2, help="closed-loop retry budget")
    parser.add_argument("--no-aim", action="store_true",
                        help="the reacting operator without the aimed set-down "
                             "(ReactionConfig.aim_set_down off), for a paired comparison")
    parser.add_argument("--jobs", type=int, default=1,
                        help="worker processes for the EMG-in-the-loop trials")
    parser.add_argument("--effort", action="store_true",
                        help="also run emg-closed+effort (the decoded grip effort mapped onto "
                        "the command) beside emg-closed, which runs without it")
    parser.add_argument("--loop-controls", nargs="+", default=[], metavar="ROW",
                        help="grasp table: run only these loop rows (of those the other "
                        "options give, e.g. emg-closed+effort+bound): the rest of the table is "
                        "then in an earlier run's file, trial for trial")
    parser.add_argument("--ensemble", type=Path, nargs="+", default=[], metavar="CKPT",
                        help="more checkpoints decoding beside --model in the loop rows, every "
                        "frame the mean of all (teleop --ensemble); the error-replay row keeps "
                        "--model alone")
    parser.add_argument("--torque-bound", action="store_true",
                        help="with --effort: also run emg-closed+effort+bound (the effort's "
                        "grip-torque bound on: the decoded effort sets the share of the servo "
                        "torque a grip may use)")
    parser.add_argument("--only", choices=("all", "grasp", "packaging", "wiping"),
                        default="all",
                        help="run only the grasp table or only one long-horizon task")
    parser.add_argument("--latch", action="store_true",
                        help="grasp table: the EMG loop rows also with the teleop grasp latch "
                        "(emg-open+latch, emg-closed+latch)")
    parser.add_argument("--categories", default="published",
                        help="grasp table categories: published (the five), all (with the "
                        "force categories fragile, heavy: crush rate), or a comma list")
    parser.add_argument("--emg-user", default=None, metavar="USER:SESSION",
                        help="whose EMG the loop rows decode (default 3:0, the benchmark "
                        "preset's held-out user); another person, e.g. 7:0, measures a model on "
                        "someone the default table does not test (to choose between models "
                        "without choosing on the test user). The error-replay row keeps its "
                        "own session")
    parser.add_argument("--retarget-config", default=None, metavar="NAME|PATH",
                        help="the glove row's retargeter (a shipped config name or a TOML "
                        "path; default: the hand's own): a retargeting change measured on the "
                        "glove row, the EMG rows unchanged")
    parser.add_argument("--glove-only", action="store_true",
                        help="long-horizon tasks: of the loop rows, run the glove row only")
    args = common.parse(parser)
    retarget_config = args.retarget_config
    if retarget_config is not None and Path(retarget_config).is_file():
        retarget_config = str(Path(retarget_config).resolve())
    if args.glove_only and args.no_glove:
        parser.error("--glove-only and --no-glove leave no loop row")
    if args.torque_bound and not args.effort:
        parser.error("--torque-bound needs --effort (it bounds the effort row's grip)")
    from dexemg_cli.errors import DexemgError
    from dexemg_cli.sim.reaction import ReactionConfig

    emg_user = common.emg_user(parser, args.emg_user)
    try:
        reaction = ReactionConfig(visuomotor_delay_s=args.delay, retries=args.retries,
                                  aim_set_down=not args.no_aim)
    except DexemgError as err:
        parser.error(str(err))
    extra = (["latch"] if args.latch else []) + (
        [] if args.categories == "published" else ["categories"])  # never over the main table
    variant = ".".join(v for v in [common.default_variant(args), *extra] if v) or None

    from dexemg_cli.hands import wave22
    from dexemg_cli.sim.bench import BenchConfig, run_benchmark
    from dexemg_cli.sim.bench_report import markdown, plot
    from dexemg_cli.sim.objects import CATEGORIES, PUBLISHED_CATEGORIES

    categories = {"published": PUBLISHED_CATEGORIES, "all": CATEGORIES}.get(
        args.categories, tuple(c.strip() for c in args.categories.split(",") if c.strip()))
    trials = args.trials or (4 if args.quick else 20)
    log("speed")
    speed = measure_speed(PUBLISHED_CATEGORIES)
    for cat, row in speed.items():
        log(f"  {cat:11s} physics {row['physics_x_realtime']:6.1f}x  whole trial "
            f"{row['trial_x_realtime']:6.1f}x  ({row['outcome']})")

    from dexemg_cli.sim.controllers import Controller
    from dexemg_cli.sim.scripted import EmgControl, Oracle

    controllers: dict[str, Controller] = {"oracle": Oracle()}
    emg_info: dict | None = None
    with tempfile.TemporaryDirectory(prefix="dexemg-simbench-") as tmp:
        model = args.model
        if model is None and args.train:
            log(f"training {args.train_kind} ({args.train:.0f} s budget) on the preset train split")
            model = train_model(Path(tmp), args.train, args.train_kind)
        if model is not None:
            from dexemg_cli.sim.emg import build_error_bank

            log(f"EMG control from {model}")
            bank = build_error_bank(model, tuple(wave22.joint_names("right")),
                                    progress=lambda m: log("  " + m))
            controllers["error-replay"] = EmgControl(bank, str(model))
            emg_info = {"checkpoint": str(model), "kind": bank.model_kind,
                        "source": bank.emg_source, "mae_rad": bank.mae_rad}
            log(f"  joint MAE on the EMG session {bank.mae_rad:.3f} rad")
        for task in ("packaging", "wiping"):
            if args.only in ("all", task):
                run_task_table(task, controllers, trials, args.seed, started, variant,
                               emg_info)
        for task in ("packaging", "wiping"):
            if args.only in ("all", task) and not args.no_loop:
                run_loop_task_table(task, args.loop_trials or trials,
                                    None if args.glove_only else
                                    model or ROOT / "sample_data" / "emg2pose-synthetic.pt",
                                    reaction, args.seed, started, variant, args.effort,
                                    emg_user, not args.no_glove, args.torque_bound,
                                    tuple(args.ensemble), retarget_config)
        if args.only in ("packaging", "wiping"):
            return
        config = BenchConfig(trials=trials, seed=args.seed, categories=categories)
        t0 = time.perf_counter()
        result = run_benchmark(
            config, controllers,
            progress=lambda d, n: log(f"  trial {d}/{n}") if d % 25 == 0 or d == n else None,
        )
        wall_s = time.perf_counter() - t0
        loop = None
        if not args.no_loop:
            loop_model = model or ROOT / "sample_data" / "emg2pose-synthetic.pt"
            loop = run_loop_rows(result, config, loop_model, args.loop_trials or trials,
                                 reaction, args.jobs, not args.no_glove,
                                 args.effort,
                                 args.latch, emg_user, args.torque_bound,
                                 tuple(args.ensemble), tuple(args.loop_controls),
                                 retarget_config)
    table = result.table()
    md = markdown(result)
    if loop is not None:
        md += ("\n\nGrasp discrimination of the loop rows (commanded hold postures against the "
               "plans, first attempts):\n\n"
               + discrimination_markdown(loop["grasp_discrimination"]))
    print()
    print(md)
    trained_oracle = table["oracle"]["trained"]["overall"].success_rate
    summary = {
        "speed": speed,
        "physics_x_realtime_min": min(r["physics_x_realtime"] for r in speed.values()),
        "trial_x_realtime_min": min(r["trial_x_realtime"] for r in speed.values()),
        "speed_target_x": SPEED_TARGET_X,
        "oracle_trained_sr": trained_oracle,
        "oracle_target_sr": ORACLE_TARGET_SR,
        "benchmark_wall_s": wall_s,
        "benchmark_x_realtime": result.speed_x_realtime(),
    }
    if "error-replay" in table:
        replay = table["error-replay"]["trained"]["overall"]
        summary["error_replay_trained_sr"] = replay.success_rate
        summary["emg_target_sr"] = EMG_TARGET_SR
        summary["emg"] = emg_info
    if loop is not None:
        summary["loop_x_realtime"] = loop["x_realtime"]
        summary["loop_wall_s"] = loop["wall_s"]
        summary["loop_model"] = loop["model"]
    for k, v in summary.items():
        if not isinstance(v, dict):
            print(f"{k:26s} {v:.3f}" if isinstance(v, float) else f"{k:26s} {v}")
    payload = {
        "machine": {"platform": platform.platform(), "python": platform.python_version(),
                    "cpus": os.cpu_count()},
        "summary": summary,
        **result.to_json(),
    }
    if loop is not None:
        payload["loop"] = loop
    common.write_results(common.results_path(__file__, variant=variant), payload, started)
    common.write_text(common.results_path(__file__, variant=variant, suffix=".md"), md)
    plot(result, common.results_path(__file__, variant=variant, suffix=".png"))



if __name__ == "__main__":
    main()
