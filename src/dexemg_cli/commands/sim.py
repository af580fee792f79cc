"""`dexemg sim`: the MuJoCo world — grasp benchmark, offscreen renders, live view, objects."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich import box
from rich.table import Table

from dexemg_cli.console import console, progress
from dexemg_cli.errors import DexemgError
from dexemg_cli.io_utils import check_output_dir
from dexemg_cli.options import SEED_MAX, check_range

if TYPE_CHECKING:
    from rich.progress import TaskID

    from dexemg_cli.sim.bench_run import BenchRun
    from dexemg_cli.sim.controllers import Controller
    from dexemg_cli.sim.emg_draw import EmgUser
    from dexemg_cli.sim.loop_spec import LoopBench

sim_app = typer.Typer(
    help="The simulated world: grasp-and-place benchmark, renders, objects.",
    no_args_is_help=True,
)


def _split(value: str, what: str) -> tuple[str, ...]:
    items = tuple(v.strip() for v in value.split(",") if v.strip())
    if not items:
        raise DexemgError(f"--{what} needs at least one name")
    return items


# `--hand` of every sim command (bench, render, view)
HAND_HELP = ("The simulated hand: wave22, or a folder from `dexemg hand import` (its plans come "
             "from the operator's glove intent, retargeted onto it).")

@sim_app.command("bench")
def bench_cmd(
    model: Path | None = typer.Option(
        None, "--model", "-m", help="Checkpoint (or ensemble file): also run EMG control beside "
        "the oracle."
    ),
    emg_session: Path | None = typer.Option(
        None, "--emg-session",
        help="Retargeted session whose EMG drives the model (default: a synthetic held-out "
        "grasp session generated and retargeted on the fly).",
    ),
    trials: int = typer.Option(20, "--trials", "-n", help="Trials per category and condition, "
                               "1 to 1000."),
    conditions: str = typer.Option("trained,unseen,novel", "--conditions",
                                   help="Any of trained, unseen, novel."),
    categories: str = typer.Option("tiny,cylinder,sphere,irregular,deformable", "--categories",
                                   help="Object categories: tiny, cylinder, sphere, irregular, "
                                   "deformable, and the force categories fragile, heavy "
                                   "(crush rate; docs/sim.md)."),
    seed: int = typer.Option(0, "--seed", help="Placement and operator-error seed, 0 to "
                         "4294967295."),
    output: Path | None = typer.Option(
        None, "--output", "-o", help="Folder for bench.json, bench.md and bench.png."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
    force: bool = typer.Option(False, "--force", "-f", help="Overwrite existing reports."),
    task: str = typer.Option(
        "grasp", "--task",
        help="grasp (the grasp-and-place table), or long-horizon packaging (box, push) or "
        "wiping (sponge sweeps a region).",
    ),
    loop: bool = typer.Option(
        False, "--loop",
        help="With --model: add EMG in the loop (emg-open, emg-closed): synthetic EMG of a "
        "held-out user decoded by the real teleop loop, with an operator who reacts "
        "(slow: about 1.5 CPU s per trial).",
    ),
    jobs: int = typer.Option(1, "--jobs", help="Worker processes for the trials, 1 to "
                             "64."),
    episodes: Path | None = typer.Option(
        None, "--episodes", help="With --loop: save every EMG trial in this folder as an "
        "episode file (EMG, commands, measured joints, judged outcome) for `dexemg export`.",
    ),
    glove: bool = typer.Option(
        True, "--glove/--no-glove",
        help="Add the glove row (the operator's glove retargeted and streamed through the "
        "real teleop loop, no EMG: the EMG rows' ceiling; about 1 CPU s per grasp trial, "
        "a few per long-horizon trial).",
    ),
    glove_config: str | None = typer.Option(
        None, "--glove-config", metavar="<name|path>",
        help="The glove row's retargeter: a shipped retarget config name or a TOML file "
        "(default: the hand's own). Measures a retargeting change on the glove row; the "
        "oracle and EMG rows are unchanged."),
    hand: str = typer.Option("wave22", "--hand", help=HAND_HELP),
    effort: bool = typer.Option(
        False, "--effort/--no-effort",
        help="With --loop: also run emg-closed+effort, the closed loop with the model's "
        "decoded grip effort mapped onto the command (emg-open and emg-closed run without it; "
        "a model without an effort output gives the same commands as emg-closed).",
    ),
    ensemble: list[Path] = typer.Option(
        None, "--ensemble", metavar="<path>",
        help="With --loop: another checkpoint decoding beside --model in the loop rows, every "
        "frame the mean of all (repeat it; as teleop --ensemble)."),
    torque_bound: bool = typer.Option(
        False, "--torque-bound", help="With --loop --effort: also run "
        "emg-closed+effort+bound, the effort row with the grip-torque bound on (the decoded "
        "effort sets the share of the servo torque a grip may use)."),
    latch: bool = typer.Option(
        False, "--latch", help="With --loop: the EMG rows with the teleop grasp latch on "
        "(emg-open+latch, emg-closed+latch, and emg-closed+effort+latch with --effort; grasp "
        "table only)."),
    emg_user: str | None = typer.Option(
        None, "--emg-user", metavar="<user:session>",
        help="With --loop: whose EMG the loop rows decode, a synthetic user and session "
        "(default 3:0, the benchmark's held-out user). Another person's table chooses between "
        "trained draws without the person the table is reported on."),
) -> None:
    """Grasp-and-place benchmark: SR and DR per category, oracle (and EMG) side by side."""
    from dexemg_cli.sim.bench_run import check_bench, run_bench
    from dexemg_cli.sim.bench_types import BenchConfig

    _check_bench_options(trials, jobs, seed, loop, model, latch, task)
    if ensemble and not loop:
        raise DexemgError("--ensemble needs --loop (the loop rows decode with it)")
    user = _emg_user(emg_user, loop)
    if torque_bound and not (loop and effort):
        raise DexemgError("--torque-bound needs --loop --effort (it bounds the effort row's "
                          "grip)")
    if glove_config is not None:
        glove_config = _check_glove_config(glove_config, glove)
    if output is not None:
        check_output_dir(output)
    if episodes is not None:
        _check_episodes(episodes, loop, task, force)
    config = BenchConfig(
        trials=trials,
        conditions=_split(conditions, "conditions"),
        categories=_split(categories, "categories"),
        seed=seed,
        hand=hand,
    )
    _check_bench_hand(hand, task, model, loop)
    check_bench(task, output, force)  # fail before minutes of work
    if emg_session is not None and model is None:
        raise DexemgError("--emg-session needs --model")
    controllers = _bench_controllers(model, emg_session)
    loop_spec = _loop_spec(model if loop else None, hand, episodes, effort, latch,
                           loop or glove, torque_bound, tuple(ensemble or ()), glove_config,
                           user=user)
    if loop_spec is not None:
        from dexemg_cli.sim.loop_control import loop_controllers
        from dexemg_cli.sim.loop_spec import loop_controls

        controllers.update(loop_controllers(loop_spec, loop_controls(loop_spec, glove)))
    with progress() as bar:
        bar_id = bar.add_task("trials" if task == "grasp" else task, total=None)
        run = run_bench(task, config, controllers, output, force,
                        progress=lambda done, total: bar.update(bar_id, completed=done,
                                                                total=total),
                        jobs=jobs)
    if as_json:
        console.print_json(json.dumps({k: v for k, v in run.payload.items() if k != "trials"}))
        return
    _print_bench(run, task, trials)
    if episodes is not None:
        console.print(f"episodes in {episodes} (`dexemg export lerobot {episodes} -o DIR`)")


def _check_bench_options(trials: int, jobs: int, seed: int, loop: bool, model: Path | None,
                         latch: bool, task: str) -> None:
    """The ranges of the numeric options and the options that need --loop."""
    check_range("--trials", trials, 1, 1000)
    check_range("--jobs", jobs, 1, 64)
    check_range("--seed", seed, 0, SEED_MAX)
    if loop and model is None:
        raise DexemgError("--loop needs --model (the checkpoint the teleop loop runs)")
    if latch and (not loop or task != "grasp"):
        raise DexemgError("--latch needs --loop on the grasp table (the latch acts on decoded "
                          "EMG; the long-horizon tasks run without it)")


def _check_bench_hand(hand: str, task: str, model: Path | None, loop: bool) -> None:
    """An imported hand runs the grasp table only, and EMG on it only through the loop."""
    if hand != "wave22" and task != "grasp":
        raise DexemgError(f"--task {task} runs on wave22 only; on an imported hand run the "
                          "grasp table (--task grasp)")
    if hand != "wave22" and model is not None and not loop:
        raise DexemgError("--model without --loop replays decoding errors measured on wave22 "
                          "labels; on an imported hand add --loop (the teleop loop on it)")


def _bench_controllers(model: Path | None, emg_session: Path | None) -> dict[str, Controller]:
    """The oracle, and with --model the EMG control (its decoded session prepared now)."""
    from dexemg_cli.sim.scripted import Oracle, emg_control

    controllers: dict[str, Controller] = {"oracle": Oracle()}
    if model is not None:
        with console.status("preparing EMG control") as status:
            controllers["emg"] = emg_control(model, emg_session,
                                             progress=lambda msg: status.update(msg))
    return controllers


def _check_glove_config(glove_config: str, glove: bool) -> str:
    """The glove row's retarget config, loaded once to fail before minutes of work; a file
    as an absolute path (the trials may run in worker processes)."""
    from dexemg_cli.retarget.config import load_config

    if not glove:
        raise DexemgError("--glove-config needs the glove row (drop --no-glove)")
    load_config(glove_config)  # a one-line error for a missing or bad config
    path = Path(glove_config)
    return str(path.resolve()) if path.is_file() else glove_config


def _emg_user(text: str | None, loop: bool) -> EmgUser:
    """--emg-user USER[:SESSION] (`EmgUser.parse`), checked up front; default the held-out
    user."""
    from dexemg_cli.sim.emg_draw import EmgUser

    if text is None:
        return EmgUser()
    if not loop:
        raise DexemgError("--emg-user needs --loop (it is whose EMG the loop rows decode)")
    return EmgUser.parse(text)


def _loop_spec(model: Path | None, hand: str, episodes: Path | None, effort: bool, latch: bool,
               wanted: bool, torque_bound: bool = False,
               ensemble: tuple[Path, ...] = (), glove_config: str | None = None, *,
               user: EmgUser) -> LoopBench | None:
    """The teleop-loop rows to run (EMG with `model`, the glove row), or None: `wanted` is
    --loop, or the glove row."""
    if not wanted:
        return None
    from dexemg_cli.sim.loop_spec import LoopBench

    return LoopBench(model=model, hand=hand, episodes=episodes, effort=effort, latch=latch,
                     torque_bound=torque_bound, ensemble=ensemble, retarget_config=glove_config,
                     user=user)


def _print_bench(run: BenchRun, task: str, trials: int) -> None:
    """The result tables: the grasp table (with the EMG and teleop-loop rows), or a
    long-horizon task's sub-phase table; then the files written."""
    if run.grasp is not None:
        console.print(_table(run.grasp))
        if "emg" in run.payload:
            emg = run.payload["emg"]
            console.print(f"EMG: {emg['kind']} on {emg['source']}; "
                          f"joint MAE {emg['mae_rad']:.3f} rad")
        if "loop" in run.payload:
            console.print(_loop_table(run.payload["loop"]["table"]))
            console.print(run.payload["loop"]["summary"])
        console.print(f"simulation speed {run.grasp.speed_x_realtime():.1f}x real time")
    else:
        console.print(_task_table(task, trials, run.payload))
    if run.written:
        console.print("wrote " + ", ".join(str(p) for p in run.written))


def _check_episodes(folder: Path, loop: bool, task: str, force: bool) -> None:
    """--episodes: only with --loop on the grasp task, into a new folder or one without
    episodes (unless --force), created now so a long run cannot fail at its first save."""
    from dexemg_cli.io_utils import make_output_dir

    if not loop:
        raise DexemgError("--episodes needs --loop (only EMG trials run the teleop loop whose "
                          "data an episode holds)")
    if task != "grasp":
        raise DexemgError("--episodes saves grasp-and-place trials; use it with --task grasp")
    if folder.is_dir() and any(folder.glob("*.mcap")) and not force:
        raise DexemgError(f"{folder} already holds episodes; pass --force to overwrite those "
                          "with the same names, or choose a new folder")
    make_output_dir(folder, parents=True)


def _loop_table(table: dict) -> Table:
    """The teleop-loop rows (glove, EMG): one-shot and with-retry SR (95 % Wilson interval)
    and DR per control and condition."""
    from dexemg_cli.sim.stats import interval_text

    out = Table(box=box.SIMPLE_HEAD, title="through the teleop loop (glove; EMG of a held-out "
                "user), SR [95 % interval]")
    for col in ("control", "condition", "one-shot SR", "with-retry SR", "one-shot DR", "DR",
                "attempts"):
        out.add_column(col, justify="left" if col in ("control", "condition") else "right")
    for control, conds in table.items():
        for cond, cells in conds.items():
            c = cells["overall"]
            out.add_row(control, cond, interval_text(c["one_shot_successes"], c["trials"]),
                        interval_text(c["successes"], c["trials"]),
                        f"{c['one_shot_dr']:.0%}", f"{c['dr']:.0%}", f"{c['attempts_mean']:.2f}")
    return out


def _task_table(task: str, trials: int, payload: dict) -> Table:
    """Long-horizon task: Grasp / Execution / One-shot / With-retry counts per controller, each
    with its 95 % Wilson interval."""
    from dexemg_cli.sim.stats import interval_text

    table = Table(box=box.SIMPLE_HEAD, title=f"{task}: sub-phase success, {trials} trials "
                  "(count, rate [95 % interval])")
    for col in ("control", "Grasp", "Execution", "One-shot SR", "With-retry SR"):
        table.add_column(col, justify="right" if col != "control" else "left")
    for name, row in payload["table"].items():
        n = row["trials"]
        table.add_row(name, *(f"{row[k]}/{n} {interval_text(row[k], n)}"
                              for k in ("grasp", "execution", "one_shot", "with_retry")))
    return table


def _table(result) -> Table:
    from dexemg_cli.sim.bench_report import CONDITION_LABELS, rows
    from dexemg_cli.sim.stats import interval_text

    cats = list(result.config.categories) + ["overall"]
    table = Table(box=box.SIMPLE_HEAD, title=f"grasp-and-place, {result.config.trials} trials "
                  "per cell: SR [95 % interval] / DR; † differs from the oracle, ‡ from the "
                  "glove (Fisher's exact test, p < 0.05)")
    marks: dict = {}
    for c in result.comparisons():
        if c.differs:
            key = (c.a, c.condition, c.category)
            marks[key] = marks.get(key, "") + ("†" if c.b == "oracle" else "‡")
    table.add_column("condition", style="bold")
    table.add_column("control")
    for c in cats:
        table.add_column(c, justify="right")
    for row in rows(result):
        table.add_row(
            CONDITION_LABELS[row["condition"]], row["controller"],
            *(f"{interval_text(row['cells'][c][3], row['cells'][c][2])}"
              f"{marks.get((row['controller'], row['condition'], c), '')} / "
              f"{row['cells'][c][1]:.0%}" for c in cats),
        )
    return table


@sim_app.command("render")
def render_cmd(
    output: Path = typer.Option(..., "--output", "-o", help="out.png, out.mp4 or out.gif."),
    obj: str | None = typer.Option(None, "--object", help="Object name (see `dexemg sim show`)."),
    category: str = typer.Option("cylinder", "--category", help="Category when no --object."),
    condition: str = typer.Option("trained", "--condition", help="trained, unseen or novel."),
    trial: int = typer.Option(0, "--trial", help="Trial index (placement seed), 0 to 10^6."),
    seed: int = typer.Option(0, "--seed", help="Placement and operator-error seed, 0 to "
                         "4294967295."),
    camera: str = typer.Option("overview", "--camera", help="overview or side."),
    width: int = typer.Option(640, "--width", help="Pixels, even, 16 to 4096."),
    height: int = typer.Option(480, "--height", help="Pixels, even, 16 to 4096."),
    fps: float = typer.Option(25.0, "--fps", help="Video frame rate, 1 to 240 (with --loop "
                              "at most 50, the teleop loop's rate)."),
    at_s: float | None = typer.Option(
        None, "--at", help="PNG: seconds into the trial, 0 to 600 (default: object lifted)."
    ),
    until_s: float | None = typer.Option(
        None, "--until", help="Video: end at this many seconds into the trial, 0.1 to 600 "
        "(with --loop the EMG trial stops there and is not judged; for short previews)."
    ),
    model: Path | None = typer.Option(
        None, "--model", "-m", help="Checkpoint the teleop loop runs (with --loop)."
    ),
    loop: bool = typer.Option(
        False, "--loop",
        help="Render EMG in the loop instead of the oracle: synthetic EMG of a held-out user "
        "decoded by the real teleop loop (safety layer included), with an operator who "
        "reacts and retries (closed loop). Needs --model; about 5 CPU s per trial.",
    ),
    open_loop: bool = typer.Option(
        False, "--open-loop", help="With --loop: the operator never reacts or retries "
        "(the emg-open control of `sim bench --loop`).",
    ),
    still: Path | None = typer.Option(
        None, "--still",
        help="With --loop and a video: also write this PNG, the oracle's trial (left) and the "
        "EMG trial (right) side by side at the grasp instant (object lifted), same object, "
        "placement and seed, each labelled.",
    ),
    force: bool = typer.Option(False, "--force", "-f", help="Overwrite OUTPUT (and --still)."),
    hand: str = typer.Option("wave22", "--hand", help=HAND_HELP),
) -> None:
    """Render one grasp-and-place trial offscreen (PNG frame or MP4/GIF video): the scripted
    oracle, or with --loop EMG in the loop, optionally beside the oracle (--still)."""
    from dataclasses import replace

    from dexemg_cli.sim.bench import trial_setup
    from dexemg_cli.sim.bench_types import BenchConfig
    from dexemg_cli.sim.objects import check_category, get_object

    check_range("--width", width, 16, 4096)
    check_range("--height", height, 16, 4096)
    check_range("--fps", fps, 1.0, 50.0 if loop else 240.0)
    check_range("--trial", trial, 0, 10**6)
    check_range("--seed", seed, 0, SEED_MAX)
    check_range("--at", at_s, 0.0, 600.0, "s")
    check_range("--until", until_s, 0.1, 600.0, "s")
    if loop and model is None:
        raise DexemgError("--loop needs --model (the checkpoint the teleop loop runs)")
    for flag, given in (("--model", model is not None), ("--open-loop", open_loop),
                        ("--still", still is not None)):
        if given and not loop:
            raise DexemgError(f"{flag} needs --loop (without it, sim render shows the oracle)")
    config = BenchConfig(trials=1, conditions=(condition,), seed=seed, hand=hand)
    if obj is not None:
        chosen = get_object(obj)
        setup = replace(trial_setup(config, condition, chosen.category, trial), obj=chosen)
    else:
        check_category(category)
        setup = trial_setup(config, condition, category, trial)
    what = f"{setup.obj.name} ({setup.category}, {setup.condition}, trial {setup.trial})"
    if loop:
        assert model is not None
        _render_loop(setup, model, "emg-open" if open_loop else "emg-closed", output, force,
                     width, height, camera, fps, at_s, until_s, still, what, hand)
        return
    from dexemg_cli.sim.render import render_trial

    with console.status("rendering"):
        info = render_trial(setup, output, force, width, height, camera, fps, at_s,
                            until_s=until_s, hand=hand)
    r = info["result"]
    console.print(f"{what}: oracle {r.outcome}; {info['frames']} frame(s) → {info['path']}")


def _render_loop(setup, model: Path, control: str, output: Path, force: bool, width: int,
                 height: int, camera: str, fps: float, at_s: float | None,
                 until_s: float | None, still: Path | None, what: str,
                 hand: str = "wave22") -> None:
    """`sim render --loop`: the EMG trial (and the oracle's, for --still) with a progress bar
    in trial seconds, then one line per trial."""
    from dexemg_cli.sim.loop_spec import LoopBench
    from dexemg_cli.sim.render import render_loop_trial

    with progress() as bar:
        tasks: dict[str, TaskID] = {}

        def on_progress(stage: str, done_s: float, total_s: float) -> None:
            if stage not in tasks:
                tasks[stage] = bar.add_task(f"{stage} (trial s)", total=total_s)
            bar.update(tasks[stage], completed=done_s, total=total_s)

        done = render_loop_trial(setup, LoopBench(model=model, hand=hand), output, force, width,
                                 height, camera, fps, at_s, until_s, still, control,
                                 on_progress)
    r = done.loop
    if done.stopped_at_s is not None:
        verdict = f"stopped at {done.stopped_at_s:g} s (--until), not judged"
    else:
        reactions = ", ".join(f"{kind} at {t_s:.1f} s" for t_s, kind in r.reactions) or "none"
        verdict = (f"{r.result.outcome} in {r.attempts_used} attempt(s); reactions: "
                   f"{reactions}")
    console.print(f"{what}: {control} {verdict}; {done.frames} frame(s) → {done.path}")
    if done.still is not None:
        console.print(f"oracle {done.oracle.outcome}; oracle vs {control} at the grasp instant "
                      f"→ {done.still}")


@sim_app.command("view")
def view_cmd(
    category: str = typer.Option("cylinder", "--category", help="Object category."),
    condition: str = typer.Option("trained", "--condition", help="trained, unseen or novel."),
    trial: int = typer.Option(0, "--trial", help="First trial index (placement seed), 0 to "
                              "10^6."),
    seed: int = typer.Option(0, "--seed", help="Placement and operator-error seed, 0 to "
                         "4294967295."),
    port: int = typer.Option(8080, "--port", help="Page port, 0 to 65535 (the next free one "
                             "if taken; 0 = any)."),
    duration: str = typer.Option(None, "--duration", help="Stop after this long (30s, 5m); "
                                 "default: until Ctrl-C."),
    hand: str = typer.Option("wave22", "--hand", help=HAND_HELP),
) -> None:
    """Serve oracle grasp-and-place trials live, in real time, on a viser page (offline)."""
    from dexemg_cli.durations import parse_duration_s
    from dexemg_cli.sim.bench_types import BenchConfig
    from dexemg_cli.sim.trial_view import serve_trials

    check_range("--trial", trial, 0, 10**6)
    check_range("--seed", seed, 0, SEED_MAX)
    check_range("--port", port, 0, 65535)
    config = BenchConfig(trials=1, conditions=(condition,), categories=(category,), seed=seed,
                         hand=hand)
    duration_s = parse_duration_s(duration)

    def on_trial(result) -> None:
        console.print(f"trial {result.trial}: {result.object_name} → {result.outcome}")

    try:
        summary = serve_trials(
            config, condition, category, first_trial=trial, port=port, duration_s=duration_s,
            on_ready=lambda url: console.print(f"viewer at [bold]{url}[/] (Ctrl-C to stop)"),
            on_trial=on_trial,
        )
    except KeyboardInterrupt:
        console.print("stopped")
        return
    console.print(f"served {summary.served_s:.1f} s, {len(summary.results)} trial(s) finished, "
                  f"{summary.frames} frames sent")


@sim_app.command("show")
def show_cmd() -> None:
    """List the object sets, the grasps the operator uses, and the teleop scenes."""
    from dexemg_cli.sim.objects import OBJECTS
    from dexemg_cli.sim.robot import SCENES
    from dexemg_cli.sim.script import grasp_plan

    table = Table(box=box.SIMPLE_HEAD, title="objects")
    for col in ("name", "category", "set", "shape", "mass", "grasp", "description"):
        table.add_column(col)
    for o in OBJECTS:
        table.add_row(o.name, o.category, o.object_set, o.shape, f"{o.mass_kg * 1000:.0f} g",
                      grasp_plan(o.category).name, o.description)
    console.print(table)
    scenes = Table(box=box.SIMPLE_HEAD, title="teleop scenes (dexemg teleop --robot sim)")
    scenes.add_column("scene")
    scenes.add_column("objects")
    for name, layout in SCENES.items():
        scenes.add_row(name, ", ".join(o for o, _ in layout) or "(table only)")
    console.print(scenes)


def register(app: typer.Typer) -> None:
    app.add_typer(sim_app, name="sim")
