"""Terminal output shared by the commands: one quiet-aware rich console and progress factory."""

from __future__ import annotations

from typing import TYPE_CHECKING

from rich.console import Console

if TYPE_CHECKING:
    from rich.progress import Progress

    from dexemg_cli.errors import DexemgError

console = Console(highlight=False)
err_console = Console(stderr=True, highlight=False, soft_wrap=True)


def set_quiet(quiet: bool) -> None:
    """Silence normal output (errors still go to stderr)."""
    console.quiet = quiet


def print_error(exc: DexemgError | OSError, verbose: bool) -> None:
    """One red line for a DexemgError, or an OSError no check caught; the traceback under -v.

    An uncaught OSError is still the environment's refusal (read-only disk, disk full, no
    permission): one line naming the path, like any bad input."""
    from rich.markup import escape

    from dexemg_cli.errors import DexemgError
    from dexemg_cli.io_utils import os_error

    if verbose:
        import traceback

        err_console.print(traceback.format_exc(), markup=False, highlight=False)
    message = str(exc) if isinstance(exc, DexemgError) else str(os_error(exc, action="use"))
    err_console.print(f"[bold red]error:[/] {escape(message)}")


def progress(transient: bool = True) -> Progress:
    """A progress bar for long work; prints nothing under --quiet."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        transient=transient,
        disable=console.quiet,
    )
