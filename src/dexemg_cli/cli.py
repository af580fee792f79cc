"""The `dexemg` command: thin typer wiring around the library.

Every module in `dexemg_cli.commands` registers its own subcommands, so adding a command never
touches this file. A `DexemgError` becomes one red line and exit code 2; `--verbose` adds the
traceback.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys

import typer
import typer.core
from rich.markup import escape

from dexemg_cli import __version__, commands
from dexemg_cli.console import err_console, print_error, set_quiet
from dexemg_cli.errors import DexemgError

# Help lists subcommands in pipeline order; modules not named here follow alphabetically.
COMMAND_ORDER = (
    "record", "retarget", "train", "eval", "teleop", "sim", "export", "info", "doctor", "hand",
    "importer",
)

# Typer ≥ 0.20 parses with its own copy of click; its usage errors are that copy's classes.
_click = getattr(typer.core, "_click", None) or __import__("click")
_USAGE_ERROR = _click.exceptions.UsageError
_NO_ARGS_IS_HELP = _click.exceptions.NoArgsIsHelpError


class _Group(typer.core.TyperGroup):
    """Turns a DexemgError from any subcommand into one red line and exit code 2."""

    def invoke(self, ctx: typer.Context):  # type: ignore[override]
        try:
            return super().invoke(ctx)
        except (DexemgError, OSError) as exc:
            print_error(exc, _state["verbose"])
            ctx.exit(2)
        except _USAGE_ERROR as exc:
            if isinstance(exc, _NO_ARGS_IS_HELP):
                raise  # prints the help, as asked
            # A bad option value is a bad input like any other: one line, exit 2.
            where = exc.ctx.command_path if exc.ctx is not None else "dexemg"
            err_console.print(f"[bold red]error:[/] {escape(exc.format_message())} "
                              f"(see `{escape(where)} --help`)")
            ctx.exit(2)


app = typer.Typer(
    name="dexemg",
    cls=_Group,
    help="Teleoperate a dexterous robot hand from forearm muscle signals (sEMG).\n\n"
    "Pipeline: record → retarget → train → eval → teleop / sim, all on MCAP session files.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode="rich",
)

_state = {"verbose": False}


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"dexemg {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Debug logging and tracebacks."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print only errors and results."),
    version: bool = typer.Option(
        False, "--version", callback=_version_callback, is_eager=True, help="Print the version."
    ),
) -> None:
    import logging  # here, not at import: `dexemg --help` never reaches this callback

    _state["verbose"] = verbose
    set_quiet(quiet)
    logging.basicConfig(level=logging.DEBUG if verbose else logging.WARNING)


def _command_modules() -> list[str]:
    names = [m.name for m in pkgutil.iter_modules(commands.__path__)]
    rank = {name: i for i, name in enumerate(COMMAND_ORDER)}
    return sorted(names, key=lambda n: (rank.get(n, len(rank)), n))


for _name in _command_modules():
    importlib.import_module(f"{commands.__name__}.{_name}").register(app)


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    except KeyboardInterrupt:
        err_console.print("[yellow]interrupted[/]")
        sys.exit(130)


if __name__ == "__main__":
    main()
