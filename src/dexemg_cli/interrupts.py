"""Ctrl-C and SIGTERM end a long run cleanly, however the process was started.

A shell starts background jobs (`cmd &` in a script) with SIGINT ignored, and `kill` sends
SIGTERM, which by default ends Python without running any cleanup. Inside `finalise_on_signals`
both raise KeyboardInterrupt in the main thread instead, so the block's `finally`/`with`
cleanup runs: a session file is finished and moved into place, a robot output is closed.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from typing import Any

SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _raise_keyboard_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


@contextlib.contextmanager
def finalise_on_signals() -> Iterator[None]:
    """For the block, SIGINT and SIGTERM raise KeyboardInterrupt (then the old handlers return).

    Outside the main thread Python cannot install handlers, so the block runs unchanged.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.signal(sig, _raise_keyboard_interrupt) for sig in SIGNALS}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)
