"""`dexemg doctor FILE [--recover]`: validate a session, or rebuild one after a crash."""

from __future__ import annotations

from pathlib import Path

import typer

from dexemg_cli.inspection import check_session, recover_session


def doctor(
    file: Path = typer.Argument(..., help="Session file (.mcap, or .mcap.partial after a crash)."),
    do_recover: bool = typer.Option(
        False, "--recover", help="Rebuild a valid, indexed file from what is intact."
    ),
    output: Path | None = typer.Option(
        None, "-o", "--output", help="Recovered file (default: NAME.recovered.mcap beside it)."
    ),
    force: bool = typer.Option(False, "--force", help="Overwrite the recovered file."),
) -> None:
    """Check CRCs, index, timestamps and schema versions; with --recover, save what is intact.

    The input file is never modified."""
    if do_recover:
        recover_session(file, output, force)
    else:
        check_session(file)


def register(app: typer.Typer) -> None:
    app.command("doctor")(doctor)
