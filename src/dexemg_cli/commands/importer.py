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
        check_emg2pose,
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
    items = expand_inputs(inputs, metadata)
    tables = {m: read_metadata_splits(m) for m in dict.fromkeys(i.metadata for i in items) if m}
    for item in items:  # every layout check before the first write
        check_emg2pose(item.path)
    results, splits = [], {"train": 0, "val": 0, "test": 0}
    unlisted: list[str] = []
    # a run that fails on its first file leaves nothing; one that fails later keeps the
    # sessions its manifest lists, and the rerun resumes from them
    with removed_on_failure(out, keep=lambda p: (p / "manifest.json").exists()), \
            progress() as bar:
        make_output_dir(out)
        task = bar.add_task("importing", total=len(items))
        for i, item in enumerate(items):
            def report(x: float, i: int = i) -> None:
                bar.update(task, completed=i + x)

            result = import_emg2pose(
                item.path, out, force=force, label_rate_hz=label_rate_hz,
                time_source=time_source, progress=report)
            results.append(result)
            for note in result.notes:
                err_console.print(f"[yellow]warning:[/] {note}")
            kept = "  (already imported from the same file: kept)" if result.resumed else ""
            console.print(f"{item.path} → {result.path}{kept}")
            if item.metadata is not None:  # after each file: a failure later loses no split
                rows = tables[item.metadata]
                _, missing = write_split_manifest(out, [result], rows, item.metadata)
                unlisted += missing
                split = rows.get(result.path.stem, {}).get("split", "").strip().lower()
                if split in splits:
                    splits[split] += 1
    resumed = sum(r.resumed for r in results)
    console.print(f"[bold green]imported[/] {len(results) - resumed} file(s) into {out}"
                  + (f", {resumed} already there" if resumed else ""))
    if tables:
        if unlisted:
            err_console.print(f"[yellow]warning:[/] {len(unlisted)} file(s) not in their "
                              f"metadata.csv have no split: {', '.join(unlisted[:5])}"
                              + (" …" if len(unlisted) > 5 else ""))
        names = ", ".join(str(m) for m in tables)
        console.print(f"splits from {names} → {out / 'manifest.json'} (train "
                      f"{splits['train']}, val {splits['val']}, test {splits['test']}); "
                      f"`dexemg train {out}` uses them")


def register(app: typer.Typer) -> None:
    app.add_typer(import_app, name="import")
