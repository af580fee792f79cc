"""`dexemg info FILE…`: what a session holds, per topic."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import typer
from rich import box
from rich.table import Table

from dexemg_cli.console import console

_META_KEYS = (
    "session_id", "subject_id", "hand_side", "source", "emg_sample_rate_hz",
    "emg_channel_count", "emg_units", "armband_rotation_deg", "format_version",
    "software_version",
)


def session_summary(path: Path) -> dict:
    """Metadata and per-topic statistics as plain data (what --json prints)."""
    from dexemg_cli.session import Session

    with Session(path) as session:
        return {
            "path": str(path),
            "size_bytes": path.stat().st_size,
            "duration_s": session.duration_s,
            "metadata": session.metadata,
            "topics": {k: dataclasses.asdict(v) for k, v in session.topics.items()},
        }


def _render(summary: dict) -> None:
    meta = summary["metadata"]
    head = Table.grid(padding=(0, 2))
    head.add_column(style="bold")
    head.add_column()
    head.add_row("file", f"{summary['path']}  ({summary['size_bytes'] / 1e6:.2f} MB)")
    head.add_row("duration", f"{summary['duration_s']:.2f} s")
    for key in _META_KEYS:
        if key in meta:
            head.add_row(key, str(meta[key]))
    extra = sorted(k for k in meta if k not in _META_KEYS)
    if extra:
        head.add_row("other metadata", ", ".join(extra))
    console.print(head)
    table = Table(box=box.SIMPLE_HEAD, pad_edge=False)
    table.add_column("topic", no_wrap=True)
    for col in ("messages", "samples", "Hz", "seconds", "gaps", "drops"):
        table.add_column(col, justify="right", no_wrap=True)
    for topic, s in summary["topics"].items():
        gaps = f"[yellow]{s['gaps']}[/]" if s["gaps"] else "0"
        drops = f"[red]{s['drops']}[/]" if s["drops"] else "0"
        table.add_row(topic, f"{s['message_count']:,}", f"{s['sample_count']:,}",
                      f"{s['rate_hz']:.1f}", f"{s['duration_s']:.2f}", gaps, drops)
    console.print(table)


def info(
    files: list[Path] = typer.Argument(..., help="Session files (.mcap)."),
    as_json: bool = typer.Option(False, "--json", help="Print machine-readable JSON."),
) -> None:
    """Show a session's metadata and per-topic messages, samples, rate, gaps and drops.

    Drops come from sequence numbers (packets lost by the device or recorder); gaps are holes
    in time."""
    summaries = [session_summary(p) for p in files]
    if as_json:
        typer.echo(json.dumps(summaries if len(summaries) > 1 else summaries[0], indent=2))
        return
    for summary in summaries:
        _render(summary)


def register(app: typer.Typer) -> None:
    app.command("info")(info)
