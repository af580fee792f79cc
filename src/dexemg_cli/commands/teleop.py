"""`dexemg teleop`: live EMG → model → safety layer → robot, and `dexemg teleop export`."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich.table import Table

from dexemg_cli.console import console
from dexemg_cli.durations import parse_duration_s
from dexemg_cli.errors import DexemgError
from dexemg_cli.interrupts import finalise_on_signals
from dexemg_cli.io_utils import check_output_path
from dexemg_cli.options import check_range

if TYPE_CHECKING:  # typing only: importing this command module opens nothing
    from dexemg_cli.teleop.robot_output import RobotOutput

teleop_app = typer.Typer(
    help="Drive the robot hand from live EMG (or a replayed session) through the safety layer.",
    invoke_without_command=True,
    no_args_is_help=False,
)

def _robot_factory(robot: str, view: bool, view_port: int, urls: list[str],
                   hand: str = "wave22") -> Callable[[Sequence[str], float], RobotOutput]:
    """How this command opens its robot output: the simulator provides `sim` (of `hand`: an
    imported hand folder brings its own MJCF), teleop the rest; `--view` wraps either. The
    address of each page served is appended to `urls`."""
    def open_robot(joint_names: Sequence[str], rate_hz: float) -> RobotOutput:
        mirror = None
        out: RobotOutput
        if robot == "sim":
            from dexemg_cli.sim.robot import SimRobot

            side = joint_names[0].split("_", 1)[0]
            out = SimRobot(scene="default", realtime=True, side=side, hand=hand)
            mirror = out.scene  # the page shows the physics
        else:
            from dexemg_cli.teleop.outputs import open_output

            out = open_output(robot, joint_names, rate_hz)
        if not view:
            return out
        from dexemg_cli.teleop.view import ViewedOutput

        try:
            viewed = ViewedOutput(out, joint_names, rate_hz, port=view_port, mirror=mirror)
        except Exception:
            out.close()
            raise
        urls.append(viewed.url)
        return viewed
    return open_robot


def _summary_table(summary) -> Table:
    table = Table(title="teleop summary", show_header=False)
    table.add_column(style="bold")
    table.add_column(justify="right")
    d = summary.as_dict()
    table.add_row("duration", f"{d['duration_s']:.2f} s")
    table.add_row("ticks / missed", f"{d['ticks']} / {d['missed_ticks']}")
    table.add_row("model update p50 / p99",
                  f"{d['update_ms_p50']:.3f} / {d['update_ms_p99']:.3f} ms")
    table.add_row("tick compute p50 / p99", f"{d['tick_ms_p50']:.3f} / {d['tick_ms_p99']:.3f} ms")
    table.add_row("latency sample→command p50 / p99",
                  f"{d['latency_ms_p50']:.2f} / {d['latency_ms_p99']:.2f} ms")
    table.add_row("clamped / rate-limited / collisions rejected",
                  f"{d['clamped']} / {d['rate_limited']} / {d['collisions_rejected']}")
    table.add_row("collision fallbacks (pose kept) / projection QP failures",
                  f"{d['collision_fallbacks']} / {d['collision_qp_failures']}")
    table.add_row("EMG NaN/inf zeroed / clipped",
                  f"{d['emg_nonfinite']} / {d['emg_clipped']}")
    table.add_row("predictions rejected (pose held, model restarted)",
                  f"{d['predictions_rejected']}")
    table.add_row("watchdog ticks", ", ".join(f"{k} {v}" for k, v in d["states"].items()))
    signal = d.get("emg_signal")
    if signal:
        measured = signal.get("measured_rate_hz")
        table.add_row("EMG rate measured / declared",
                      f"{'–' if measured is None else f'{measured:.1f}'} / "
                      f"{signal['declared_rate_hz']:g} Hz")
        bad = [f"{kind} {', '.join(f'ch{c}' for c in signal[key])}"
               for kind, key in (("flat", "flat_channels"), ("stuck", "stuck_channels"))
               if signal[key]]
        table.add_row("EMG channels", "; ".join(bad) or "no flat or stuck channel")
    effort = d.get("effort")
    if effort:
        table.add_row("grip effort mean / max (≥ 0.5)",
                      f"{effort['mean']:.2f} / {effort['max']:.2f} "
                      f"({effort['share_above_0_5']:.0%} of frames)")
        table.add_row("effort closure: ticks closing / max",
                      f"{effort['closing_ticks']} / {effort['closure_max_rad']:.3f} rad"
                      if effort["mapped"] else "off ([effort] enabled = false)")
    return table


@teleop_app.callback()
def teleop_cmd(
    ctx: typer.Context,
    model: Path = typer.Option(None, "--model", help="Checkpoint (.pt) from `dexemg train`, or an "
                              "ensemble file from `dexemg model ensemble` (its members decode "
                              "together)."),
    ensemble: list[Path] = typer.Option(
        None, "--ensemble", metavar="<path>",
        help="Another checkpoint decoding beside --model, every frame the mean of all (repeat "
        "it: independently trained draws of one recipe; streamed, draws of one configuration run "
        "as one batched network)."),
    emg: str = typer.Option(None, "--emg", help="EMG source: replay:SESSION.mcap, lsl:type=EMG, "
                            "gforce[:ADDRESS], synthetic[:user=U,session=S] (the synthetic "
                            "operator, live)."),
    wrist: str = typer.Option(None, "--wrist", help="Wrist tracker source (replay:…, openvr, "
                              "lsl:type=MoCap); omit for a fixed hand base."),
    robot: str = typer.Option("none", "--robot", help="Output: sim | lsl | none."),
    hand: str = typer.Option("wave22", "--hand", help="The robot hand: a built-in name "
                             "(wave22), a folder from `dexemg hand import`, or a URDF. It "
                             "must be the hand the model was trained for (joint names, axes, "
                             "limits); --sim "
                             "simulates it."),
    convert: bool = typer.Option(False, "--convert", help="Run a model made for this hand "
                                 "in another joint convention (a checkpoint from before hand "
                                 "fingerprints) by converting it exactly on load."),
    sim: bool = typer.Option(False, "--sim", help="Shorthand for --robot sim."),
    log: Path = typer.Option(None, "--log", help="Write everything received and sent to this "
                             ".mcap."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing --log file."),
    rate: float = typer.Option(None, "--rate", help="Control rate in Hz, 1 to 1000 "
                               "\\[default: 50]."),
    mode: str = typer.Option(None, "--mode", help="stream (state carried) | window (published "
                             "sliding window) \\[default: stream]."),
    smoothing: float = typer.Option(None, "--smoothing", help="Exponential smoothing m across "
                                    "predictions, w_i = exp(-m·i), 0 to 100; 0 = off "
                                    "\\[default: 0]."),
    duration: str = typer.Option(None, "--duration", help="Stop after this long (10s, 5m); "
                                 "default: until the replay ends or q / Ctrl-C."),
    calibrate_wrist: bool = typer.Option(False, "--calibrate-wrist", help="Take the first "
                                         "tracker pose as the calibration pose (or press c)."),
    config: Path = typer.Option(None, "--config", help="TOML with \\[loop], \\[safety], "
                                "\\[watchdog], \\[signal], \\[wrist] settings (docs/teleop.md)."),
    threads: int = typer.Option(None, "--threads", help="Torch threads, 0 to 256 (0 = auto)."),
    latch: bool = typer.Option(False, "--latch", help="Grasp latch: hold the closed fingers "
                               "after a sustained decoded closure, release on a sustained "
                               "decoded opening (\\[latch] in --config; off by default)."),
    torque_bound: bool = typer.Option(
        False, "--torque-bound", help="Grip-torque bound: the decoded effort sets the share of "
        "the servo torque a grip may use, through each finger's measured angle (needs an "
        "effort model and --sim; \\[effort] torque_bound in --config; off by default)."),
    view: bool = typer.Option(False, "--view", help="Serve a live 3D hand + joint plots page "
                              "(viser, offline; needs the view extra)."),
    view_port: int = typer.Option(8080, "--view-port", help="Port of the --view page, 0 to "
                                  "65535 (the next free one if taken; 0 = any)."),
    no_panel: bool = typer.Option(False, "--no-panel", help="No live panel; print a summary only."),
) -> None:
    """Run the control loop: [bold]dexemg teleop --sim --emg replay:SESSION.mcap --model CKPT[/]."""
    if ctx.invoked_subcommand is not None:
        return
    from dexemg_cli.teleop.panel import KeyReader, Panel
    from dexemg_cli.teleop.runner import options_from_cli, run_teleop

    if model is None or emg is None:
        raise DexemgError("teleop needs --model CKPT and --emg SOURCE "
                          "(e.g. --emg replay:sample_data/session.mcap)")
    if sim:
        if robot not in ("none", "sim"):
            raise DexemgError(f"--sim conflicts with --robot {robot}")
        robot = "sim"
    if robot not in ("sim", "lsl", "none"):
        raise DexemgError(f"unknown --robot {robot!r}; choose sim, lsl or none")
    check_range("--rate", rate, 1.0, 1000.0, "Hz")
    check_range("--smoothing", smoothing, 0.0, 100.0)
    check_range("--threads", threads, 0, 256)
    check_range("--view-port", view_port, 0, 65535)
    if log is not None:
        if log.suffix != ".mcap":
            raise DexemgError(f"the teleop log must be an .mcap file, got {log}")
        check_output_path(log, force)
    opts = options_from_cli(
        model, emg, wrist=wrist, robot=robot, hand=hand, log=log, force=force,
        duration_s=parse_duration_s(duration), calibrate_wrist=calibrate_wrist, view=view,
        view_port=view_port, config_path=config, rate_hz=rate, mode=mode, smoothing=smoothing,
        threads=threads, convert=convert, latch=latch, torque_bound=torque_bound,
        ensemble=tuple(ensemble or ()),
    )
    show_panel = not no_panel and not console.quiet
    holder: dict = {}
    urls: list[str] = []
    open_robot = _robot_factory(robot, view, view_port, urls, hand)

    def on_loop(lp) -> None:
        holder["loop"] = lp
        for url in urls:
            console.print(f"viewer at [bold]{url}[/]")
    with KeyReader() as keys:
        def stop() -> bool:
            if keys.calibrate.is_set():
                keys.calibrate.clear()
                holder["loop"].request_calibration()
            return keys.quit.is_set()

        # SIGTERM ends the run like q / Ctrl-C (output closed, log finished), --log or not.
        with finalise_on_signals():
            if show_panel:
                with Panel(console, opts.config.loop.rate_hz) as panel:
                    summary = run_teleop(opts, on_status=panel.update, stop=stop,
                                         on_loop=on_loop, open_robot=open_robot)
            else:
                summary = run_teleop(opts, stop=stop, on_loop=on_loop, open_robot=open_robot)
    if show_panel:
        console.print()
    console.print(_summary_table(summary))
    if log is not None:
        console.print(f"log written to [bold]{log}[/]")


@teleop_app.command("export")
def export_cmd(
    checkpoint: Path = typer.Argument(..., help="Checkpoint to export."),
    out: Path = typer.Option(None, "--out", "-o", help="Output file \\[default: CKPT.window.ts]."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing output."),
    ticks: int = typer.Option(500, "--ticks", help="Ticks to time each variant over, 20 to "
                              "100000."),
    keep_slower: bool = typer.Option(False, "--keep-slower", help="Write the export even when it "
                                     "is not faster than eager PyTorch."),
) -> None:
    """TorchScript-compile window mode; kept only if measurably faster (used automatically)."""
    from dexemg_cli.teleop.export import export_checkpoint

    check_range("--ticks", ticks, 20, 100_000)

    result = export_checkpoint(checkpoint, out, force=force, ticks=ticks, keep_slower=keep_slower)
    table = Table(title="per-tick streaming update (batch 1)")
    for col in ("variant", "p50 ms", "p99 ms"):
        table.add_column(col, justify="right")
    for name, (p50, p99) in result.timings_ms.items():
        table.add_row(name, f"{p50:.3f}", f"{p99:.3f}")
    console.print(table)
    console.print(result.message)


def register(app: typer.Typer) -> None:
    app.add_typer(teleop_app, name="teleop")
