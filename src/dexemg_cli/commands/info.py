"""`dexemg info FILE…`: what a session holds, per topic."""

from __future__ import annotations

from pathlib import Path

import typer

from dexemg_cli.inspection import show_info


def info(
    files: list[Path] = typer.Argument(..., help="Session files (.mcap)."),
    as_json: bool = typer.Option(False, "--json", help="Print machine-readable JSON."),
) -> None:
    """Show a session's metadata and per-topic messages, samples, rate, gaps and drops.

    Drops come from sequence numbers (packets lost by the device or recorder); gaps are holes
    in time."""
    show_info(files, as_json)


def register(app: typer.Typer) -> None:
    app.command("info")(info)
