"""`dexemg record`: a session from the synthetic operator, the benchmark preset, or live devices."""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich import box
from rich.console import Group
from rich.live import Live
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from dexemg_cli.console import console, progress
from dexemg_cli.durations import parse_duration_s
from dexemg_cli.errors import DexemgError
from dexemg_cli.interrupts import finalise_on_signals
from dexemg_cli.options import SEED_MAX, check_range

if TYPE_CHECKING:
    from dexemg_cli.devices.quality import EmgQuality
    from dexemg_cli.devices.recorder import RecorderStatus, StreamStatus

PROTOCOL_TASKS = ("grasp", "objects", "rotate", "free", "rest")


def parse_protocol(text: str) -> tuple[str, ...]:
    """`grasp,rotate,free` → ('grasp', 'rotate', 'free'), checked against the known tasks."""
    tasks = tuple(t.strip() for t in text.split(",") if t.strip())
    bad = [t for t in tasks if t not in PROTOCOL_TASKS]
    if not tasks or bad:
        raise DexemgError(
            f"bad protocol {text!r}; list tasks from {', '.join(PROTOCOL_TASKS)}, comma-separated"
        )
    return tasks


# ------------------------------------------------------------------------ synthetic
def _record_synthetic(out: Path, user: int, session: int, duration_s: float,
                      protocol: tuple[str, ...], seed: int | None, hand: str,
                      force: bool, physiology: str | None = None,
                      cues: list | None = None) -> None:
    from dexemg_cli.session import Session, SessionWriter
    from dexemg_cli.session.writer import check_session_output
    from dexemg_cli.synth import generate, load_synth_config, session_metadata

    if out.suffix != ".mcap":
        raise DexemgError(f"the output of a recording is an .mcap file, got {out}")
    check_session_output(out, force)
    config = load_synth_config(None, user=user, session=session, duration_s=duration_s,
                               protocol=protocol, seed=seed, hand_side=hand,
                               physiology=physiology)
    with progress() as bar:
        task = bar.add_task("synthesising", total=100)
        with SessionWriter(out, metadata=session_metadata(config), force=force,
                           flush_interval_s=None) as writer:  # bytes depend on the seed alone
            generate(config, writer,
                     progress=lambda frac: bar.update(task, completed=100.0 * frac),
                     cues=_synthetic_cues(cues) if cues else None)
    with Session(out) as s:
        console.print(f"[green]wrote[/] {out}  ({s.duration_s:.1f} s, "
                      f"{len(s.topics)} topics, {out.stat().st_size / 1e6:.2f} MB)")


def _load_cue_option(text: str) -> list:
    """`--cues effort` (the built-in timed grip-effort protocol) or a protocol.toml path."""
    from dexemg_cli.devices.recorder import load_cues

    if text == "effort":
        from dexemg_cli.devices.effort_cues import effort_protocol

        return effort_protocol()
    return load_cues(Path(text))


def _synthetic_cues(cues: list) -> list:
    """Timed effort cues as the synthetic operator's schedule (each needs a duration and an
    effort level: the operator can only follow squeeze cues)."""
    from dexemg_cli.devices.effort_cues import effort_cue_name
    from dexemg_cli.synth.cue_motion import EffortCue

    out, t = [], 0.0
    for cue in cues:
        if cue.duration_s <= 0 or cue.effort is None:
            raise DexemgError("the synthetic operator follows timed grip-effort cues only "
                              "(every cue with duration_s and effort); use --cues effort, or "
                              "record devices for other protocols")
        out.append(EffortCue(t, t + cue.duration_s, cue.effort, effort_cue_name(cue.effort)))
        t += cue.duration_s
    return out


def _record_preset(name: str, out: Path, force: bool) -> None:
    if name != "benchmark":
        raise DexemgError(f"unknown preset {name!r}; the only preset is 'benchmark'")
    if out.suffix == ".mcap":
        raise DexemgError("--preset benchmark writes a folder of sessions; give -o DIR/")
    from dexemg_cli.synth import write_benchmark_preset
    with progress() as bar:
        task = bar.add_task("benchmark sessions", total=100)
        manifest = write_benchmark_preset(
            out, force=force, progress=lambda frac: bar.update(task, completed=100.0 * frac)
        )
    console.print(f"[green]wrote[/] benchmark set, manifest {manifest}")


# -------------------------------------------------------------------------- devices
def _keys(on_advance) -> contextlib.AbstractContextManager[bool]:
    """Space/Enter on a terminal call `on_advance`; no-op without a terminal."""
    from dexemg_cli.terminal import key_presses

    return key_presses(lambda key: key in (" ", "\n", "\r") and on_advance())


def _panel(status: RecorderStatus) -> Group:
    """The live view: streams, EMG quality per channel, the current cue."""
    streams, quality = _streams_table(status.streams)
    parts: list = []
    clock = f"{status.elapsed_s:6.1f} s"
    if status.duration_s:
        clock += f" / {status.duration_s:.0f} s"
    parts.append(Text(f"recording  {clock}   (Ctrl-C to stop)", style="bold"))
    parts.append(streams)
    if quality is not None:
        parts.append(_quality_table(quality))
    if status.cue_count:
        parts.append(_cue_part(status))
    for event in status.events[-3:]:
        parts.append(Text(event, style="yellow"))
    return Group(*parts)


def _streams_table(stream_states: Sequence[StreamStatus]) -> tuple[Table, EmgQuality | None]:
    """The streams table (rate, samples, drops, state per stream) and the EMG quality of the
    last stream that reports one (None when none does)."""
    streams = Table(box=box.SIMPLE_HEAD, pad_edge=False, title="streams", title_justify="left")
    for col in ("stream", "device", "Hz", "nominal", "samples", "dropped", "state"):
        streams.add_column(col, justify="left" if col in ("stream", "device", "state") else "right")
    quality = None
    for st in stream_states:
        if st.failed:
            state = f"[red]failed: {st.failed}[/]"
        elif st.stalled:
            state = "[yellow]stalled[/]"
        else:
            state = "[green]ok[/]"
        dropped = f"[red]{st.dropped_samples}[/]" if st.dropped_samples else "0"
        streams.add_row(st.name, st.device, f"{st.rate_hz:.1f}", f"{st.nominal_rate_hz:g}",
                        f"{st.samples:,}", dropped, state)
        if st.quality is not None:
            quality = st.quality
    return streams, quality


def _quality_table(quality: EmgQuality) -> Table:
    """RMS, saturation and mains share per channel, warnings coloured."""
    q = Table(box=box.SIMPLE_HEAD, pad_edge=False, title="EMG quality (last 1 s)",
              title_justify="left")
    q.add_column("")
    for i in range(len(quality.rms_uV)):
        q.add_column(f"ch{i + 1}", justify="right")
    q.add_row("RMS µV", *[f"{v:.1f}" for v in quality.rms_uV])
    q.add_row("saturated %", *[
        f"[red]{100 * v:.1f}[/]" if v > 0.01 else f"{100 * v:.1f}" for v in quality.saturation
    ])
    mains = quality.mains_hz
    q.add_row(f"mains {mains:g} Hz %" if mains == mains else "mains %", *[
        f"[yellow]{100 * v:.0f}[/]" if v > 0.3 else f"{100 * v:.0f}"
        for v in quality.mains_fraction
    ])
    return q


def _cue_part(status: RecorderStatus) -> Panel | Text:
    """The current cue (and the next one), or that the protocol is finished."""
    if status.cue is None:
        return Text("protocol finished", style="green")
    body = Text(status.cue.prompt, style="bold cyan")
    if status.next_cue is not None:
        body.append(f"\nnext: {status.next_cue.prompt}", style="dim")
    title = f"cue {status.cue_index + 1}/{status.cue_count} — Space/Enter for the next"
    return Panel(body, title=title, title_align="left")


def _record_devices(out: Path, emg: str | None, glove: str | None, wrist: str | None,
                    duration_s: float | None, cues_path: str | None, subject: str,
                    session: int, hand: str, force: bool) -> None:
    from dexemg_cli.devices.recorder import (
        device_metadata,
        open_sources,
        record_session,
    )
    from dexemg_cli.session.writer import check_session_output

    if out.suffix != ".mcap":
        raise DexemgError(f"the output of a recording is an .mcap file, got {out}")
    check_session_output(out, force)  # fail before connecting to any device
    cues = _load_cue_option(cues_path) if cues_path is not None else None
    specs = {"emg": emg, "glove": glove, "wrist": wrist}
    specs = {k: v for k, v in specs.items() if v}
    sources = open_sources(specs)
    meta = device_metadata(specs, sources, subject_id=subject,
                           session_id=f"{subject}-session{session:02d}", hand_side=hand)
    if cues_path is not None:
        meta["cues_file"] = str(cues_path)
    live = Live(console=console, refresh_per_second=4, transient=False)
    recorder_ref: list = []
    with contextlib.ExitStack() as stack:
        if not console.quiet:
            stack.enter_context(live)
        stack.enter_context(_keys(lambda: recorder_ref and recorder_ref[0].advance_cue()))
        final = record_session(
            out, sources, meta, duration_s=duration_s, cues=cues, force=force,
            on_status=(None if console.quiet else lambda st: live.update(_panel(st))),
            on_recorder=recorder_ref.append,
        )
    if not console.quiet and not console.is_terminal:
        console.print()  # the last frame of the panel ends without a newline off a terminal
    lost = sum(s.dropped_samples for s in final.streams)
    failed = [s.name for s in final.streams if s.failed]
    note = f", [red]{lost} samples lost[/]" if lost else ""
    note += f", [red]failed: {', '.join(failed)}[/]" if failed else ""
    console.print(f"[green]wrote[/] {out}  ({final.elapsed_s:.1f} s{note})")


# -------------------------------------------------------------------------- command
DEFAULT_PROTOCOL = "grasp,rotate,free"


def record_cmd(
    output: Path = typer.Option(..., "--output", "-o", help="Session file (.mcap), or a folder "
                                "with --preset."),
    source: str = typer.Option(
        "", "--source", help="synthetic or devices (default: devices when --emg/--glove/--wrist "
        "is given, else synthetic)."),
    user: int = typer.Option(0, "--user", min=0, help="Synthetic user / subject number."),
    session: int = typer.Option(0, "--session", min=0, help="Session number of that user."),
    duration: str = typer.Option("", "--duration", help="Length: 90s, 5m, 1h (synthetic "
                                 "default 60s; devices record until Ctrl-C)."),
    protocol: str = typer.Option(DEFAULT_PROTOCOL, "--protocol",
                                 help="Synthetic tasks in order, comma-separated."),
    seed: int | None = typer.Option(None, "--seed", help="Synthetic seed, 0 to 4294967295 "
                                    "(default: from user and session)."),
    preset: str = typer.Option("", "--preset", help="'benchmark': the standard multi-user set."),
    emg: str | None = typer.Option(None, "--emg", help="lsl:QUERY (e.g. lsl:type=EMG) or "
                                   "gforce[:ADDRESS]."),
    glove: str | None = typer.Option(None, "--glove", help="lsl:QUERY (e.g. lsl:name=Manus)."),
    wrist: str | None = typer.Option(None, "--wrist", help="lsl:QUERY (MoCap) or openvr."),
    cues: str | None = typer.Option(None, "--cues", help="'effort': the timed grip-effort "
                                    "protocol (rest, light, firm, maximal holds; also with the "
                                    "synthetic source), or protocol.toml: prompts advanced with "
                                    "Space/Enter (or timed), written as /task/segment."),
    subject: str = typer.Option("", "--subject", help="Subject id of a device recording "
                                "(default: userNN from --user)."),
    hand: str = typer.Option("right", "--hand", help="right or left."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing output."),
    physiology: str | None = typer.Option(None, "--physiology", help="Synthetic EMG "
                                   "physiology: v2 (motor units, the default) or v1 (the "
                                   "earlier generator; docs/synthetic.md)."),
) -> None:
    """Record a session: synthetic (no hardware), the benchmark preset, or live devices.

    Examples: [bold]dexemg record --duration 5m -o s.mcap[/] ·
    [bold]dexemg record --preset benchmark -o bench/[/] ·
    [bold]dexemg record --emg lsl:type=EMG --glove lsl:name=Manus --wrist openvr --cues
    protocol.toml -o live.mcap[/] (see docs/recording.md).
    """
    # Ctrl-C and SIGTERM stop a recording cleanly even when started with SIGINT ignored.
    with finalise_on_signals():
        _record(output, source, user, session, duration, protocol, seed, preset, emg, glove,
                wrist, cues, subject, hand, force, physiology)


def _record(output: Path, source: str, user: int, session: int, duration: str, protocol: str,
            seed: int | None, preset: str, emg: str | None, glove: str | None,
            wrist: str | None, cues: str | None, subject: str, hand: str, force: bool,
            physiology: str | None = None) -> None:
    has_devices = any((emg, glove, wrist))
    mode = source or ("devices" if has_devices else "synthetic")
    if hand not in ("right", "left"):
        raise DexemgError(f"--hand must be right or left, not {hand!r}")
    check_range("--seed", seed, 0, SEED_MAX)
    if physiology is not None and (preset or mode != "synthetic"):
        raise DexemgError("--physiology chooses the synthetic EMG of one session; the benchmark "
                          "preset and device recordings do not take it")
    if preset:
        one_session = [name for name, given in (
            ("--source", source not in ("", "synthetic")),
            ("--emg/--glove/--wrist", has_devices),
            ("--user", user != 0), ("--session", session != 0), ("--duration", bool(duration)),
            ("--protocol", protocol != DEFAULT_PROTOCOL), ("--seed", seed is not None),
            ("--cues", cues is not None), ("--subject", bool(subject)),
            ("--hand", hand != "right")) if given]
        if one_session:  # they were ignored: the preset's set is fixed
            raise DexemgError(f"--preset writes its fixed set of users and sessions; "
                              f"{', '.join(one_session)} describe one recording (drop them)")
        _record_preset(preset, output, force)
        return
    duration_s: float | None  # a live recording may run until stopped
    if mode == "synthetic":
        if has_devices:
            raise DexemgError("--emg/--glove/--wrist record live devices; drop --source synthetic")
        cue_list, synth_s = _synthetic_plan(cues, protocol, duration)
        _record_synthetic(output, user, session, synth_s, parse_protocol(protocol), seed,
                          hand, force, physiology, cue_list)
    elif mode == "devices":
        if not has_devices:
            raise DexemgError("--source devices needs at least one of --emg, --glove, --wrist")
        duration_s = parse_duration_s(duration) if duration else None
        _record_devices(output, emg, glove, wrist, duration_s, cues,
                        subject.strip() or f"user{user:02d}", session, hand, force)
    else:
        raise DexemgError(f"--source must be synthetic or devices, not {mode!r}")


def _synthetic_plan(cues: str | None, protocol: str, duration: str) -> tuple[list | None, float]:
    """(cues, seconds) of a synthetic recording: the cue file's timed protocol (its own length
    unless --duration is given), else the task protocol for --duration (60 s by default)."""
    if cues is None:
        return None, parse_duration_s(duration or "60s")
    if protocol != DEFAULT_PROTOCOL:
        raise DexemgError("--cues and --protocol both choose what the synthetic "
                          "operator does; give one")
    from dexemg_cli.devices.effort_cues import protocol_duration_s

    cue_list = _load_cue_option(cues)
    _synthetic_cues(cue_list)  # refuse untimed cues before any work
    return cue_list, parse_duration_s(duration) if duration else protocol_duration_s(cue_list)


def register(app: typer.Typer) -> None:
    app.command("record")(record_cmd)
