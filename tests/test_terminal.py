"""Key presses from a real pseudo-terminal: delivered one by one, terminal restored after."""

from __future__ import annotations

import io
import os
import pty
import sys
import termios
import time

from dexemg_cli.terminal import key_presses


def test_keys_from_a_terminal_reach_the_callback_and_the_mode_is_restored(monkeypatch) -> None:
    master, slave = pty.openpty()
    stdin = os.fdopen(slave, "r")
    try:
        monkeypatch.setattr(sys, "stdin", stdin)
        before = termios.tcgetattr(slave)
        keys: list[str] = []
        with key_presses(keys.append) as reading:
            assert reading
            assert not termios.tcgetattr(slave)[3] & termios.ICANON  # cbreak: no line buffer
            os.write(master, b"c q")
            deadline = time.monotonic() + 5.0
            while len(keys) < 3 and time.monotonic() < deadline:
                time.sleep(0.01)
        assert keys == ["c", " ", "q"]
        assert termios.tcgetattr(slave) == before
    finally:
        stdin.close()
        os.close(master)


def test_without_a_terminal_nothing_is_read(monkeypatch) -> None:
    monkeypatch.setattr(sys, "stdin", io.StringIO("c"))
    keys: list[str] = []
    with key_presses(keys.append) as reading:
        assert reading is False
    assert keys == []
