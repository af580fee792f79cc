"""What `dexemg info` and `dexemg doctor` print: read-only inspection of session files.

Kept free of typer so the launcher's fast path can run these commands without loading the CLI
framework (see `launcher.py`); `commands/info.py` and `commands/doctor.py` wire the same
functions into typer for help, completion and every other form of their command lines.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from rich import box
from rich.table import Table

from dexemg_cli.console import console
from dexemg_cli.errors import DexemgError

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


def show_info(files: list[Path], as_json: bool) -> None:
    """Print each session's summary as tables, or all of them as one JSON document."""
    summaries = [session_summary(p) for p in files]
    if as_json:
        # Plain print: JSON is a result, printed under --quiet too, never re-wrapped.
        print(json.dumps(summaries if len(summaries) > 1 else summaries[0], indent=2))
        return
    for summary in summaries:
        _render(summary)


def check_session(file: Path) -> None:
    """Validate CRCs, index, timestamps and schema versions; a problem is a DexemgError."""
    from dexemg_cli.session.recover import validate

    v = validate(file)
    if v.ok:
        console.print(f"[green]ok[/] {file}: {v.message_count:,} messages, "
                      f"{len(v.topics)} topics, CRCs and index valid")
        return
    for problem in v.problems[1:]:
        console.print(f"  [yellow]-[/] {problem}")
    raise DexemgError(f"{file}: {v.problems[0]}; `dexemg doctor --recover {file}` "
                      "saves what is intact")


def recover_session(file: Path, output: Path | None, force: bool) -> None:
    """Rebuild a valid, indexed copy of what is intact in `file` (never modified)."""
    from dexemg_cli.session.recover import recover

    r = recover(file, output, force=force)
    console.print(f"[green]recovered[/] {r.messages:,} messages spanning {r.span_s:.2f} s "
                  f"→ {r.output}")
    for topic, count in sorted(r.topics.items()):
        lost = r.lost_counts.get(topic)
        note = f"  ({lost:,} not kept)" if lost else ""
        console.print(f"  {topic:24s} {count:>9,} messages{note}")
    for line in r.dropped:
        console.print(f"  [yellow]skipped[/] {line}")
