"""Single key presses from an interactive terminal, for the live panels (record, teleop).

The terminal goes into cbreak mode (keys arrive without Enter, Ctrl-C still interrupts) and a
background thread hands each key to a callback; the terminal settings are restored on exit.
Without a terminal on stdin (pipes, CI) nothing is read and nothing is changed.
"""

from __future__ import annotations

import contextlib
import os
import select
import sys
import threading
from collections.abc import Callable, Iterator

POLL_S = 0.1  # how often the reader thread checks for the end of the panel


@contextlib.contextmanager
def key_presses(on_key: Callable[[str], object]) -> Iterator[bool]:
    """Call `on_key(key)` for each key pressed while the block runs; yields whether keys are
    read (False without an interactive stdin). Keys arrive as one-character strings."""
    if not sys.stdin.isatty():
        yield False
        return
    import termios
    import tty

    fd = sys.stdin.fileno()
    saved = termios.tcgetattr(fd)
    done = threading.Event()

    def loop() -> None:
        while not done.is_set():
            ready, _, _ = select.select([fd], [], [], POLL_S)
            if ready:
                key = os.read(fd, 1).decode(errors="ignore")
                if key:
                    on_key(key)

    tty.setcbreak(fd)
    thread = threading.Thread(target=loop, name="panel-keys", daemon=True)
    thread.start()
    try:
        yield True
    finally:
        done.set()
        thread.join(timeout=2 * POLL_S + 0.3)
        with contextlib.suppress(termios.error):
            termios.tcsetattr(fd, termios.TCSADRAIN, saved)
