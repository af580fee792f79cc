"""The live terminal panel: tick rate, latency percentiles, signal quality, watchdog state.

Rendering happens at ~4 Hz from the loop's status callback, off the command path. `KeyReader`
turns single key presses (`c` calibrate the wrist, `q` quit) into flags the loop polls.
"""

from __future__ import annotations

import contextlib
import threading

from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

from dexemg_cli.teleop.loop import TeleopStatus
from dexemg_cli.teleop.safety import WatchdogState
from dexemg_cli.terminal import key_presses

_STATE_STYLE = {
    WatchdogState.WAITING: "yellow", WatchdogState.OK: "green",
    WatchdogState.HOLD: "bold yellow", WatchdogState.REST: "bold red",
}


def render_status(status: TeleopStatus, rate_hz: float, title: str = "dexemg teleop") -> Group:
    """A rich renderable of one status snapshot."""
    loop = Table(title=title, show_header=False, box=None, pad_edge=False)
    loop.add_column(style="bold")
    loop.add_column()
    rate_style = "green" if status.tick_rate_hz >= 0.98 * rate_hz else "yellow"
    loop.add_row("time", f"{status.elapsed_s:7.1f} s   ticks {status.ticks}")
    loop.add_row("tick rate", Text(f"{status.tick_rate_hz:6.1f} Hz (target {rate_hz:g})",
                                   style=rate_style))
    loop.add_row("missed ticks", Text(str(status.missed_ticks),
                                      style="green" if status.missed_ticks == 0 else "red"))
    p50, p95, p99 = status.latency_ms
    loop.add_row("latency (sample → command)", f"p50 {p50:5.2f}  p95 {p95:5.2f}  p99 {p99:5.2f} ms")
    u50, u99 = status.update_ms
    loop.add_row("model update", f"p50 {u50:5.2f}  p99 {u99:5.2f} ms")
    state_text = Text(status.watchdog.value.upper(), style=_STATE_STYLE[status.watchdog])
    if status.watchdog in (WatchdogState.HOLD, WatchdogState.REST):
        state_text.append(f"  (EMG stalled {status.stalled_ms:.0f} ms)")
    loop.add_row("watchdog", state_text)
    c = status.counters
    loop.add_row("safety", f"clamped {c.clamped}  rate-limited {c.rate_limited}  "
                           f"collisions rejected {c.collisions_rejected}")
    if c.emg_nonfinite or c.emg_clipped or c.predictions_rejected:
        loop.add_row("bad input", Text(
            f"EMG NaN/inf zeroed {c.emg_nonfinite}  clipped {c.emg_clipped}  "
            f"poses rejected {c.predictions_rejected}", style="yellow"))
    if status.wrist_seen:
        loop.add_row("wrist", "calibrated" if status.wrist_calibrated else
                     "absolute (press c to calibrate)")
    channels = Table(title="EMG channels", box=None, pad_edge=False)
    for col in ("ch", "RMS µV", "mains %", "status"):
        channels.add_column(col, justify="right")
    if not status.channels:
        channels.add_row("–", "–", "–", Text("filling window", style="dim"))
    for i, q in enumerate(status.channels):
        problems = [name for name, bad in (("flat", q.flat), ("saturated", q.saturated),
                                           ("mains", q.mains_overload)) if bad]
        state = Text(", ".join(problems) or "ok", style="red" if problems else "green")
        channels.add_row(str(i), f"{q.rms_uV:8.1f}", f"{100 * q.mains_fraction:5.1f}", state)
    return Group(loop, channels, Text("c: calibrate wrist   q / Ctrl-C: stop", style="dim"))


class Panel:
    """A rich Live display fed by the loop's status callback."""

    def __init__(self, console: Console, rate_hz: float) -> None:
        self._rate_hz = rate_hz
        self._live = Live(console=console, refresh_per_second=4, transient=False,
                          auto_refresh=False)

    def __enter__(self) -> Panel:
        self._live.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self._live.__exit__(None, None, None)

    def update(self, status: TeleopStatus) -> None:
        self._live.update(render_status(status, self._rate_hz), refresh=True)


class KeyReader:
    """`c` (calibrate) and `q` (quit) from an interactive stdin, as events (no-op otherwise)."""

    def __init__(self) -> None:
        self.calibrate = threading.Event()
        self.quit = threading.Event()
        self._keys = contextlib.ExitStack()

    def __enter__(self) -> KeyReader:
        self._keys.enter_context(key_presses(self._on_key))
        return self

    def _on_key(self, key: str) -> None:
        key = key.lower()
        if key == "c":
            self.calibrate.set()
        elif key == "q":
            self.quit.set()

    def __exit__(self, *exc: object) -> None:
        self._keys.close()
