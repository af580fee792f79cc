"""`dexemg import emg2pose FILE.hdf5|DIR… -o DIR/`: bring public datasets into session files."""

from __future__ import annotations

from pathlib import Path

import typer

from dexemg_cli.console import console, err_console, progress
from dexemg_cli.errors import DexemgError
from dexemg_cli.io_utils import check_output_dir, make_output_dir, removed_on_failure
from dexemg_cli.options import check_range
from dexemg_cli.train.import_options import DEFAULT_LABEL_RATE_HZ, TIME_SOURCES

import_app = typer.Typer(help="Convert public datasets into session files.", no_args_is_help=True)


@import_app.command("emg2pose")
def emg2pose_cmd(
    inputs: list[Path] = typer.Argument(..., help="emg2pose HDF5 files, or folders of them."),
    out: Path = typer.Option(..., "--out", "-o", help="Folder for the .mcap sessions."),
    metadata: Path = typer.Option(
        None, "--metadata",
        help="emg2pose's metadata.csv: its train/val/test split goes into OUT/manifest.json "
             "(found by itself in an input folder)."),
    time_source: str = typer.Option(
        "auto", "--time-source",
        help=f"Sample clock: {', '.join(TIME_SOURCES)} (auto: the time column if it agrees "
             "with the sample_rate attribute, else the attribute, with a warning)."),
    label_rate_hz: float = typer.Option(
        DEFAULT_LABEL_RATE_HZ,
        help="Rate of the written joint labels in Hz, above 0 and at most 2000 (and the EMG "
             "rate)."),
    force: bool = typer.Option(False, "--force", help="Overwrite existing sessions."),
) -> None:
    """Convert emg2pose recordings (16 ch, 2 kHz, 20 angles; IK failures masked)."""
    from dexemg_cli.train.importer import (
        expand_inputs,
        import_emg2pose,
        read_metadata_splits,
        write_split_manifest,
    )

    check_range("--label-rate-hz", label_rate_hz, 0.0, 2000.0, "Hz", lo_open=True)
    check_output_dir(out)  # new or existing; its parent must exist (the output rule)
    if time_source not in TIME_SOURCES:
        raise DexemgError(f"unknown --time-source {time_source!r}; choose from "
                          f"{', '.join(TIME_SOURCES)}")
    files, found_metadata = expand_inputs(inputs)
    metadata = metadata or found_metadata
    rows = read_metadata_splits(metadata) if metadata is not None else None
    results = []
    with removed_on_failure(out), progress() as bar:
        make_output_dir(out)
        task = bar.add_task("importing", total=len(files))
        for i, f in enumerate(files):
            result = import_emg2pose(
                f, out, force=force, label_rate_hz=label_rate_hz, time_source=time_source,
                progress=lambda x, i=i: bar.update(task, completed=i + x))
            results.append(result)
            for note in result.notes:
                err_console.print(f"[yellow]warning:[/] {note}")
            console.print(f"{f} → {result.path}")
    console.print(f"[bold green]imported[/] {len(files)} file(s) into {out}")
    if rows is not None:
        manifest, unlisted = write_split_manifest(out, results, rows, metadata)
        if unlisted:
            err_console.print(f"[yellow]warning:[/] {len(unlisted)} file(s) not in {metadata} "
                              f"have no split: {', '.join(unlisted[:5])}"
                              + (" …" if len(unlisted) > 5 else ""))
        counts = {s: sum(1 for r in results if rows.get(r.path.stem, {}).get("split", "")
                         .strip().lower() == s) for s in ("train", "val", "test")}
        console.print(f"splits from {metadata} → {manifest} (train {counts['train']}, "
                      f"val {counts['val']}, test {counts['test']}); `dexemg train {out}` "
                      "uses them")


def register(app: typer.Typer) -> None:
    app.add_typer(import_app, name="import")
