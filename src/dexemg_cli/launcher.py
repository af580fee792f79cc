"""The `dexemg` entry point: session inspection starts at once, everything else goes to typer.

`dexemg info FILE…` and `dexemg doctor FILE` are what people run in shell loops over folders of
recordings, so their start-up is most of their cost. Typer ≥ 0.26 validates every parameter that
is not a plain flag through a pydantic TypeAdapter: importing pydantic and building one costs
about 0.1 s, as much as importing typer and rich together. So those two command lines, when they
hold nothing but global flags, the command, file arguments and `--json`, run their typer-free
bodies (`inspection.py`) directly, with the same output, errors and exit codes as through typer
(tested). Any other shape (`--help`, an option this matcher does not know, `--recover`, no file)
goes through typer, which defines the commands and their help.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

_GLOBAL_FLAGS = {"-q": "quiet", "--quiet": "quiet", "-v": "verbose", "--verbose": "verbose"}


@dataclass(frozen=True)
class InspectCall:
    """A command line the fast path runs: `info FILE… [--json]` or `doctor FILE`."""

    command: str
    files: tuple[Path, ...]
    as_json: bool = False
    quiet: bool = False
    verbose: bool = False


def match_inspection(argv: Sequence[str]) -> InspectCall | None:
    """The inspection call `argv` (without the program name) spells, or None for typer."""
    flags: set[str] = set()
    i = 0
    while i < len(argv) and argv[i] in _GLOBAL_FLAGS:
        flags.add(_GLOBAL_FLAGS[argv[i]])
        i += 1
    if i == len(argv) or argv[i] not in ("info", "doctor"):
        return None
    command, rest = argv[i], list(argv[i + 1:])
    as_json = command == "info" and "--json" in rest
    files = [a for a in rest if a != "--json"] if command == "info" else rest
    if not files or any(not a or a.startswith("-") for a in files):
        return None
    if command == "doctor" and len(files) != 1:
        return None
    return InspectCall(command, tuple(Path(a) for a in files), as_json,
                       "quiet" in flags, "verbose" in flags)


def run_inspection(call: InspectCall) -> int:
    """Run the call as the typer command would: output, one-line errors, exit code."""
    # info and doctor do no linear algebra, and OpenBLAS starting a thread per core when numpy
    # loads costs more than the rest of the command on a small machine.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from dexemg_cli.console import print_error, set_quiet
    from dexemg_cli.errors import DexemgError
    from dexemg_cli.inspection import check_session, show_info

    set_quiet(call.quiet)
    if call.verbose:  # nothing on these paths logs below debug level, so only -v needs a handler
        import logging

        logging.basicConfig(level=logging.DEBUG)
    try:
        if call.command == "info":
            show_info(list(call.files), call.as_json)
        else:
            check_session(call.files[0])
    except (DexemgError, OSError) as exc:
        print_error(exc, call.verbose)
        return 2
    return 0


def main() -> None:
    """Console-script entry point."""
    call = match_inspection(sys.argv[1:])
    if call is None:
        from dexemg_cli.cli import main as typer_main

        typer_main()
        return
    try:
        sys.exit(run_inspection(call))
    except KeyboardInterrupt:
        from dexemg_cli.console import err_console

        err_console.print("[yellow]interrupted[/]")
        sys.exit(130)
