"""`dexemg eval`: accuracy of a checkpoint (and baselines) on labelled sessions, or a comparison
of two earlier reports."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich.markup import escape
from rich.table import Table

from dexemg_cli.console import console
from dexemg_cli.errors import DexemgError

if TYPE_CHECKING:
    from dexemg_cli.evaluate.results import EvalResults


def _summary_tables(results: EvalResults) -> list[Table]:
    from dexemg_cli.evaluate import report

    models = [m.name for m in results.models]
    head = Table(title=f"Evaluation ({results.mode} mode, {len(results.sessions)} "
                       f"session(s), labels {results.label_topic})",
                 title_justify="left")
    head.add_column("metric")
    head.add_column("unit", style="dim")
    for name in models:
        head.add_column(name, justify="right")
    for label, unit, cells in report.headline_rows(results):
        head.add_row(label, unit, *cells)
    tables = [head]
    for key, title in (("per_task", "MAE by task (rad)"),
                       ("per_category", "MAE by object category (rad)"),
                       ("per_finger_rad", "MAE by finger (rad)"),
                       ("per_group_rad", "MAE by joint group (rad)")):
        rows = report.breakdown_rows(results, key)
        if not rows:
            continue
        t = Table(title=title, title_justify="left")
        t.add_column("subset")
        for name in models:
            t.add_column(name, justify="right")
        for name, cells in rows:
            t.add_row(name, *cells)
        tables.append(t)
    targets = report.target_rows(results)
    if targets:
        t = Table(title=f"Targets (active frames), {models[0]}", title_justify="left")
        for col in ("target", "value", "met"):
            t.add_column(col, justify="left" if col == "target" else "right")
        for target, value, met in targets:
            t.add_row(target, value, "[green]yes[/]" if met == "yes" else "[red]no[/]")
        tables.append(t)
    return tables


def _compare(report_a: Path, report_b: Path, as_json: bool) -> None:
    from dexemg_cli.evaluate import report

    a = report.load_report(report_a)
    b = report.load_report(report_b)
    comparison = report.compare_reports(a, b)
    if as_json:
        payload = {name: [d.__dict__ for d in diffs] for name, diffs in comparison}
        console.print_json(data=report.json_safe(payload))
        return
    for name, diffs in comparison:
        t = Table(title=f"{escape(name)}: {escape(str(report_a))} → {escape(str(report_b))}",
                  title_justify="left")
        for col in ("metric", "A", "B", "B − A", "change"):
            t.add_column(col, justify="left" if col == "metric" else "right")
        for d in diffs:
            rel = "–" if d.relative is None else f"{100 * d.relative:+.1f} %"
            t.add_row(d.metric, report.fmt(d.a), report.fmt(d.b), report.fmt(d.delta), rel)
        console.print(t)


def eval_cmd(
    sessions: list[Path] = typer.Argument(None, help="Labelled session files (.mcap), or two "
                                          "report folders with --compare.",
                                          show_default=False),
    model: Path = typer.Option(None, "--model", "-m", help="Checkpoint to evaluate (an "
                               "ensemble file: its members together)."),
    output: Path = typer.Option(None, "--output", "-o",
                                help="Report folder: report.md, report.html, metrics.json, PNGs."),
    mode: str = typer.Option("window", "--mode",
                             help="window (each window from rest, as published) or stream "
                                  "(state carried over the whole session)."),
    as_json: bool = typer.Option(False, "--json", help="Print metrics.json to stdout."),
    baseline: list[Path] = typer.Option(None, "--baseline",
                                        help="Another checkpoint to report side by side "
                                             "(repeatable)."),
    write_predictions: Path = typer.Option(
        None, "--write-predictions",
        help="Copy the session with /model/prediction added (a folder for several sessions)."),
    urdf: Path = typer.Option(None, "--urdf",
                              help="Robot URDF for the distance metrics (default: wave22)."),
    allow_unsegmented: bool = typer.Option(False, "--allow-unsegmented",
                                           help="Accept sessions without /task/segment."),
    compare: bool = typer.Option(False, "--compare",
                                 help="Compare two report folders per metric: "
                                      "`dexemg eval --compare REPORT_A REPORT_B`."),
    convert: bool = typer.Option(False, "--convert",
                                 help="Evaluate a model made for the labels' hand in another "
                                      "joint convention (a checkpoint from before hand "
                                      "fingerprints) by converting it exactly on load."),
    force: bool = typer.Option(False, "--force", help="Overwrite existing outputs."),
) -> None:
    """Measure a model's accuracy per joint, finger, group, task and object category."""
    if compare:
        if model is not None or len(sessions or []) != 2:
            raise DexemgError("--compare takes exactly two report folders: "
                              "dexemg eval --compare REPORT_A REPORT_B")
        _compare(sessions[0], sessions[1], as_json)
        return
    if model is None:
        raise DexemgError("pass --model CHECKPOINT (or --compare REPORT_A REPORT_B)")
    _check_run(sessions, mode, output, write_predictions, force)
    from dexemg_cli.evaluate import runner

    def note(msg: str) -> None:
        if not as_json:
            console.print(f"[dim]{escape(msg)}…[/]")

    evaluation = runner.evaluate(
        [model, *(baseline or [])], sessions, mode=mode, urdf=urdf,
        require_segments=not allow_unsegmented, progress=note, convert=convert,
    )
    if output is not None:
        note(f"writing the report to {output}")
        runner.write_report(evaluation, output, force=force)
    written: list[Path] = []
    if write_predictions is not None:
        written = runner.write_predictions(evaluation, write_predictions, force=force)
    if as_json:
        typer.echo(evaluation.results.to_json(), nl=False)
        return
    _print_results(evaluation.results, output, written)


def _check_run(sessions: list[Path] | None, mode: str, output: Path | None,
               write_predictions: Path | None, force: bool) -> None:
    """Refuse before any model runs: no session, an unknown mode, or an output that could not
    be written (a file, a missing parent, an earlier report, a read-only disk)."""
    if not sessions:
        raise DexemgError("pass at least one SESSION.mcap to evaluate on")
    if mode not in ("window", "stream"):
        raise DexemgError(f"unknown --mode {mode!r}; use window or stream")
    if output is not None:
        from dexemg_cli.evaluate.runner import is_report
        from dexemg_cli.io_utils import check_output_folder

        check_output_folder(output, force, owned=is_report, what="report")
    if write_predictions is not None and len(sessions) == 1:
        from dexemg_cli.io_utils import check_output_path

        check_output_path(write_predictions, force)
        if write_predictions.suffix != ".mcap":
            raise DexemgError("--write-predictions needs a path ending in .mcap")


def _print_results(results: EvalResults, output: Path | None, written: list[Path]) -> None:
    """The summary tables (or with --quiet the headline line) and where the files went."""
    from dexemg_cli.evaluate import report

    for table in _summary_tables(results):
        console.print(table)
    if console.quiet:  # --quiet: the headline result only
        main = results.models[0]
        tasks = main.metrics["per_task"]
        parts = [f"active-frame MAE {report.fmt(main.metrics['active']['mae_rad'])} rad"]
        parts += [f"{k} {report.fmt(tasks[k]['mae_rad'])}" for k in ("grasp", "rotate")
                  if k in tasks]
        typer.echo(f"{main.name}: " + ", ".join(parts))
    if output is not None:
        console.print(f"report: [bold]{escape(str(output / 'report.html'))}[/] "
                      f"(and report.md, metrics.json)")
    for path in written:
        console.print(f"predictions: [bold]{escape(str(path))}[/] (/model/prediction)")


def register(app: typer.Typer) -> None:
    app.command("eval")(eval_cmd)
