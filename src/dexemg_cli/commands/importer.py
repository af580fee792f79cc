"""`dexemg import emg2pose FILE.hdf5… -o DIR/`: bring public datasets into session files."""

from __future__ import annotations

from pathlib import Path

import typer

from dexemg_cli.console import console, progress
from dexemg_cli.errors import DexemgError
from dexemg_cli.io_utils import check_writable
from dexemg_cli.options import check_range
from dexemg_cli.train.importer import import_emg2pose

import_app = typer.Typer(help="Convert public datasets into session files.", no_args_is_help=True)


@import_app.command("emg2pose")
def emg2pose_cmd(
    files: list[Path] = typer.Argument(..., help="emg2pose HDF5 files."),
    out: Path = typer.Option(..., "--out", "-o", help="Folder for the .mcap sessions."),
    label_rate_hz: float = typer.Option(100.0, help="Rate of the written joint labels in Hz, "
                                        "above 0 and at most 2000 (and the EMG rate)."),
    force: bool = typer.Option(False, "--force", help="Overwrite existing sessions."),
) -> None:
    """Convert emg2pose recordings (16 ch, 2 kHz, 20 angles; IK failures masked)."""
    check_range("--label-rate-hz", label_rate_hz, 0.0, 2000.0, "Hz", lo_open=True)
    if not out.is_dir():
        raise DexemgError(f"output folder {out} does not exist; create it first")
    check_writable(out)
    with progress() as bar:
        task = bar.add_task("importing", total=len(files))
        for i, f in enumerate(files):
            written = import_emg2pose(
                f, out, force=force, label_rate_hz=label_rate_hz,
                progress=lambda x, i=i: bar.update(task, completed=i + x))
            console.print(f"{f} → {written}")
    console.print(f"[bold green]imported[/] {len(files)} file(s) into {out}")


def register(app: typer.Typer) -> None:
    app.add_typer(import_app, name="import")
