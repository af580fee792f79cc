"""`dexemg retarget SESSION.mcap`: glove keypoints → collision-free robot joint targets."""

from __future__ import annotations

import time
from pathlib import Path

import typer
from rich import box
from rich.markup import escape
from rich.table import Table

from dexemg_cli.console import console, err_console, progress

PROGRESS_AFTER_S = 10.0


def retarget_cmd(
    session: Path = typer.Argument(..., help="Session with /glove/keypoints."),
    output: Path | None = typer.Option(
        None, "--output", "-o", help="Output session (default: SESSION.retargeted.mcap)."
    ),
    config: str | None = typer.Option(
        None, "--config", "-c",
        help="Retarget config: a TOML file or a shipped name (wave22-manus-25, "
        "wave22-mediapipe-21). Default: the shipped one for the robot and the session's skeleton.",
    ),
    robot: str | None = typer.Option(
        None, "--robot", "-r", help="Built-in hand name (wave22) or a URDF path."
    ),
    force: bool = typer.Option(False, "--force", "-f", help="Overwrite OUTPUT if it exists."),
    solver: str | None = typer.Option(
        None, "--solver",
        help="QP solver: osqp (warm started, the default) or any solver qpsolvers has "
        "installed (daqp, proxqp, clarabel, piqp, ...). Default: the config's [solver] qp_solver.",
    ),
) -> None:
    """Retarget glove keypoints to robot joint targets (/robot/joint_targets)."""
    from dexemg_cli.retarget.pipeline import retarget_session

    with progress() as bar:
        task = bar.add_task("retargeting", total=None)

        logged = {"t": time.monotonic(), "frac": 0.0}
        start = logged["t"]

        def tick(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)
            if console.is_terminal or console.quiet:
                return
            # no TTY, no bar: for the logs of long runs, a progress line every 10 % or 30 s
            # once the run has taken PROGRESS_AFTER_S (short runs stay quiet)
            now, frac = time.monotonic(), done / max(total, 1)
            if now - start < PROGRESS_AFTER_S:
                return
            if frac - logged["frac"] >= 0.1 or now - logged["t"] >= 30 or done == total:
                logged.update(t=now, frac=frac)
                elapsed = now - start
                left = elapsed / frac - elapsed if frac > 0 else float("nan")
                err_console.print(f"retarget: {done}/{total} frames ({100 * frac:.0f} %), "
                                  f"{elapsed:.0f} s elapsed, ~{left:.0f} s left")

        s = retarget_session(session, output, config=config, robot=robot, force=force,
                             progress=tick, qp_solver=solver)
    table = Table(box=box.SIMPLE, pad_edge=False, show_header=False,
                  title=f"retargeted → {s.output}")
    table.add_column(style="bold")
    table.add_column(justify="right")
    rows = [
        ("robot / side", f"{s.robot} / {s.side}"),
        ("config", s.config),
        ("QP solver", s.qp_solver),
        ("skeleton", s.skeleton),
        ("scale", f"{s.scale:.4f}"),
        ("frames", f"{s.frames:,}"),
        ("residual median / p99", f"{s.residual_median_mm:.2f} / {s.residual_p99_mm:.2f} mm"),
        ("time per frame median / p99",
         f"{s.ms_per_frame_median:.3f} / {s.ms_per_frame_p99:.3f} ms"),
        ("frames repaired", f"{s.repaired:,}"),
        ("frames held (collision)", f"{s.held - s.missing - s.qp_failed:,}"),
        ("frames held (missing keypoints)", f"{s.missing:,}"),
        ("frames held (QP failed)", f"{s.qp_failed:,}"),
    ]
    for k, v in rows:
        table.add_row(k, v)
    console.print(table)
    if s.qp_failed:
        console.print(f"[yellow]{s.qp_failed:,} frames held because the {s.qp_solver} QP found no "
                      "solution; see [solver] in docs/retargeting.md[/]")
    for w in s.warnings:
        err_console.print(f"[yellow]warning:[/] {escape(w)}")


def register(app: typer.Typer) -> None:
    app.command("retarget")(retarget_cmd)
