"""`dexemg sim`: the MuJoCo world — grasp benchmark, offscreen renders, live view, objects."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich import box
from rich.table import Table

from dexemg_cli.console import console, progress
from dexemg_cli.errors import DexemgError
from dexemg_cli.io_utils import atomic_output, check_output_dir, check_output_path, make_output_dir
from dexemg_cli.options import check_range

sim_app = typer.Typer(
    help="The simulated world: grasp-and-place benchmark, renders, objects.",
    no_args_is_help=True,
)


def _split(value: str, what: str) -> tuple[str, ...]:
    items = tuple(v.strip() for v in value.split(",") if v.strip())
    if not items:
        raise DexemgError(f"--{what} needs at least one name")
    return items


@sim_app.command("bench")
def bench_cmd(
    model: Path | None = typer.Option(
        None, "--model", "-m", help="Checkpoint: also run EMG control beside the oracle."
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
                                   help="Object categories."),
    seed: int = typer.Option(0, "--seed", help="Placement and operator-error seed."),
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
) -> None:
    """Grasp-and-place benchmark: SR and DR per category, oracle (and EMG) side by side."""
    from dexemg_cli.sim.bench import BenchConfig, run_benchmark
    from dexemg_cli.sim.report import write_reports

    check_range("--trials", trials, 1, 1000)
    if output is not None:
        check_output_dir(output, parents=True)
    config = BenchConfig(
        trials=trials,
        conditions=_split(conditions, "conditions"),
        categories=_split(categories, "categories"),
        seed=seed,
    )
    if output is not None and output.exists():
        for name in ("bench.json", "bench.md", "bench.png"):  # fail before minutes of work
            check_output_path(output / name, force)
    controllers: dict = {"oracle": None}
    extra: dict = {}
    if emg_session is not None and model is None:
        raise DexemgError("--emg-session needs --model")
    if model is not None:
        from dexemg_cli.hands import wave22
        from dexemg_cli.sim.emg import build_error_bank

        with console.status("preparing EMG control") as status:
            bank = build_error_bank(
                model, tuple(wave22.joint_names("right")), emg_session,
                progress=lambda msg: status.update(msg),
            )

        def emg_factory(setup):
            return bank.source_for(setup.category, setup.trial)

        emg_factory.per_trial = True  # type: ignore[attr-defined]
        controllers["emg"] = emg_factory
        extra["emg"] = {"checkpoint": str(model), "kind": bank.model_kind,
                        "source": bank.emg_source, "mae_rad": bank.mae_rad,
                        "trials_per_category": {k: len(v) for k, v in bank.trials.items()}}
    if task != "grasp":
        _run_task(task, trials, seed, controllers, extra, output, as_json, force)
        return
    with progress() as bar:
        bar_id = bar.add_task("trials", total=None)
        result = run_benchmark(
            config, controllers,
            progress=lambda done, total: bar.update(bar_id, completed=done, total=total),
        )
    if output is not None:
        paths = write_reports(result, output, force, extra)
    if as_json:
        payload = result.to_json()
        payload.update(extra)
        console.print_json(json.dumps({k: v for k, v in payload.items() if k != "trials"}))
        return
    console.print(_table(result))
    if model is not None:
        console.print(
            f"EMG: {extra['emg']['kind']} on {extra['emg']['source']}; "
            f"joint MAE {extra['emg']['mae_rad']:.3f} rad"
        )
    console.print(f"simulation speed {result.speed_x_realtime():.1f}x real time")
    if output is not None:
        console.print("wrote " + ", ".join(str(p) for p in paths.values()))


def _run_task(task: str, trials: int, seed: int, controllers: dict, extra: dict,
              output: Path | None, as_json: bool, force: bool) -> None:
    """Long-horizon task: Grasp / Execution / One-shot / With-retry counts per controller."""
    from dexemg_cli.sim.tasks import TASKS, run_task

    if task not in TASKS:
        raise DexemgError(f"unknown task {task!r}; choose grasp or one of {', '.join(TASKS)}")
    sources = {}
    for name, ctrl in controllers.items():
        sources[name] = None if ctrl is None else (
            lambda category, k, _c=ctrl: _c(_TaskTrial(category, k))
        )
    path = None if output is None else output / f"{task}.json"
    if path is not None:
        make_output_dir(output, parents=True)
        check_output_path(path, force)
    with progress() as bar:
        bar_id = bar.add_task(task, total=None)
        result = run_task(task, trials, sources, seed,
                          lambda d, n: bar.update(bar_id, completed=d, total=n))
    result.update(extra)
    if path is not None:
        with atomic_output(path, force) as tmp:
            tmp.write_text(json.dumps(result, indent=2) + "\n")
    if as_json:
        console.print_json(json.dumps({k: v for k, v in result.items() if k != "trials"}))
        return
    table = Table(box=box.SIMPLE_HEAD, title=f"{task}: sub-phase success, {trials} trials")
    for col in ("control", "Grasp", "Execution", "One-shot SR", "With-retry SR"):
        table.add_column(col, justify="right" if col != "control" else "left")
    for name, row in result["table"].items():
        n = row["trials"]
        table.add_row(name, *(f"{row[k]}/{n}" for k in ("grasp", "execution", "one_shot",
                                                           "with_retry")))
    console.print(table)
    if path is not None:
        console.print(f"wrote {path}")


class _TaskTrial:
    """The two fields an EMG source factory reads from a trial."""

    def __init__(self, category: str, trial: int):
        self.category = category
        self.trial = trial


def _table(result) -> Table:
    from dexemg_cli.sim.report import CONDITION_LABELS, rows

    cats = list(result.config.categories) + ["overall"]
    table = Table(box=box.SIMPLE_HEAD, title=f"grasp-and-place, {result.config.trials} trials "
                  "per cell (SR / DR)")
    table.add_column("condition", style="bold")
    table.add_column("control")
    for c in cats:
        table.add_column(c, justify="right")
    for row in rows(result):
        table.add_row(
            CONDITION_LABELS[row["condition"]], row["controller"],
            *(f"{row['cells'][c][0]:.0%} / {row['cells'][c][1]:.0%}" for c in cats),
        )
    return table


@sim_app.command("render")
def render_cmd(
    output: Path = typer.Option(..., "--output", "-o", help="out.png, out.mp4 or out.gif."),
    obj: str | None = typer.Option(None, "--object", help="Object name (see `dexemg sim show`)."),
    category: str = typer.Option("cylinder", "--category", help="Category when no --object."),
    condition: str = typer.Option("trained", "--condition", help="trained, unseen or novel."),
    trial: int = typer.Option(0, "--trial", help="Trial index (placement seed), 0 to 10^6."),
    seed: int = typer.Option(0, "--seed"),
    camera: str = typer.Option("overview", "--camera", help="overview or side."),
    width: int = typer.Option(640, "--width", help="Pixels, 16 to 4096."),
    height: int = typer.Option(480, "--height", help="Pixels, 16 to 4096."),
    fps: float = typer.Option(25.0, "--fps", help="Video frame rate, 1 to 240."),
    at_s: float | None = typer.Option(
        None, "--at", help="PNG: seconds into the trial, 0 to 600 (default: object lifted)."
    ),
    force: bool = typer.Option(False, "--force", "-f", help="Overwrite OUTPUT."),
) -> None:
    """Render one oracle grasp-and-place trial offscreen (PNG frame or MP4/GIF video)."""
    from dataclasses import replace

    from dexemg_cli.sim.bench import BenchConfig, trial_setup
    from dexemg_cli.sim.objects import get_object
    from dexemg_cli.sim.render import render_trial

    check_range("--width", width, 16, 4096)
    check_range("--height", height, 16, 4096)
    check_range("--fps", fps, 1.0, 240.0)
    check_range("--trial", trial, 0, 10**6)
    check_range("--at", at_s, 0.0, 600.0, "s")
    config = BenchConfig(trials=1, conditions=(condition,), seed=seed)
    if obj is not None:
        chosen = get_object(obj)
        setup = replace(trial_setup(config, condition, chosen.category, trial), obj=chosen)
    else:
        setup = trial_setup(config, condition, category, trial)
    with console.status("rendering"):
        info = render_trial(setup, output, force, width, height, camera, fps, at_s)
    r = info["result"]
    console.print(
        f"{setup.obj.name} ({setup.category}, {setup.condition}): {r.outcome}; "
        f"{info['frames']} frame(s) → {info['path']}"
    )


@sim_app.command("view")
def view_cmd(
    category: str = typer.Option("cylinder", "--category", help="Object category."),
    condition: str = typer.Option("trained", "--condition", help="trained, unseen or novel."),
    trial: int = typer.Option(0, "--trial", help="First trial index (placement seed), 0 to "
                              "10^6."),
    seed: int = typer.Option(0, "--seed", help="Placement and operator-error seed."),
    port: int = typer.Option(8080, "--port", help="Page port, 0 to 65535 (the next free one "
                             "if taken; 0 = any)."),
    duration: str = typer.Option(None, "--duration", help="Stop after this long (30s, 5m); "
                                 "default: until Ctrl-C."),
) -> None:
    """Serve oracle grasp-and-place trials live, in real time, on a viser page (offline)."""
    from dexemg_cli.durations import parse_duration_s
    from dexemg_cli.sim.bench import BenchConfig
    from dexemg_cli.sim.view import serve_trials

    check_range("--trial", trial, 0, 10**6)
    check_range("--port", port, 0, 65535)
    config = BenchConfig(trials=1, conditions=(condition,), categories=(category,), seed=seed)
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
    from dexemg_cli.sim.operator import GRASPS
    from dexemg_cli.sim.robot import SCENES

    table = Table(box=box.SIMPLE_HEAD, title="objects")
    for col in ("name", "category", "set", "shape", "mass", "grasp", "description"):
        table.add_column(col)
    for o in OBJECTS:
        table.add_row(o.name, o.category, o.object_set, o.shape, f"{o.mass_kg * 1000:.0f} g",
                      GRASPS[o.category].name, o.description)
    console.print(table)
    scenes = Table(box=box.SIMPLE_HEAD, title="teleop scenes (dexemg teleop --robot sim)")
    scenes.add_column("scene")
    scenes.add_column("objects")
    for name, layout in SCENES.items():
        scenes.add_row(name, ", ".join(o for o, _ in layout) or "(table only)")
    console.print(scenes)


def register(app: typer.Typer) -> None:
    app.add_typer(sim_app, name="sim")
