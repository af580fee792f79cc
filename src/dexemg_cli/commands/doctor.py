"""`dexemg doctor FILE [--recover]`: validate a session, or rebuild one after a crash."""

from __future__ import annotations

from pathlib import Path

import typer

from dexemg_cli.console import console
from dexemg_cli.errors import DexemgError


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
    from dexemg_cli.session.recover import recover, validate

    if do_recover:
        r = recover(file, output, force=force)
        console.print(f"[green]recovered[/] {r.messages:,} messages spanning {r.span_s:.2f} s "
                      f"→ {r.output}")
        for topic, count in sorted(r.topics.items()):
            console.print(f"  {topic:24s} {count:>9,} messages")
        return
    v = validate(file)
    if v.ok:
        console.print(f"[green]ok[/] {file}: {v.message_count:,} messages, "
                      f"{len(v.topics)} topics, CRCs and index valid")
        return
    for problem in v.problems[1:]:
        console.print(f"  [yellow]-[/] {problem}")
    raise DexemgError(f"{file}: {v.problems[0]}; `dexemg doctor --recover {file}` "
                      "saves what is intact")


def register(app: typer.Typer) -> None:
    app.command("doctor")(doctor)
