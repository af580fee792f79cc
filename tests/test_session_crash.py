"""A recording killed with SIGKILL loses at most ~1 s; `doctor --recover` restores the rest."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.session import Session

RECORDER = r"""
import sys, time
import numpy as np
from dexemg_cli.session import SessionWriter
path = sys.argv[1]
t0 = time.time_ns()
with SessionWriter(path, {"session_id": "crash", "emg_sample_rate_hz": 500.0,
                          "emg_channel_count": 8}) as w:
    i = 0
    while True:
        t = t0 + i * 20_000_000
        while time.time_ns() < t:
            time.sleep(0.001)
        w.write_emg(t, np.full((10, 8), float(i), np.float32), 500.0)
        if i % 2 == 0:
            w.write_keypoints(t, np.zeros((25, 3)))
        print(i, flush=True)
        i += 1
"""


def test_sigkill_then_recover(tmp_path: Path) -> None:
    out = tmp_path / "rec.mcap"
    proc = subprocess.Popen([sys.executable, "-c", RECORDER, str(out)], stdout=subprocess.PIPE,
                            text=True)
    last = -1
    deadline = time.monotonic() + 60
    assert proc.stdout is not None
    for line in proc.stdout:  # wait for ~3 s of data in real time
        last = int(line)
        if last >= 150 or time.monotonic() > deadline:
            break
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    partial = out.with_name("rec.mcap.partial")
    assert partial.exists() and not out.exists()
    before = partial.read_bytes()

    result = CliRunner().invoke(app, ["doctor", "--recover", str(partial)])
    assert result.exit_code == 0, result.output
    assert partial.read_bytes() == before  # the source is never modified
    recovered = tmp_path / "rec.recovered.mcap"
    with Session(recovered) as s:
        _, samples = s.emg()
        chunks_saved = len(samples) // 10
        assert s.metadata["session_id"] == "crash"
        assert s.topics["/emg/raw"].drops == 0
    # The recorder had written `last` chunks of 20 ms; at most 1 s (50 chunks) may be lost.
    assert chunks_saved >= last + 1 - 50, (chunks_saved, last)
    assert samples[-1, 0] == chunks_saved - 1  # contiguous from the start, nothing reordered


def _stop_and_check(tmp_path: Path, sig: int, preexec=None) -> None:
    """Run RECORDER, send `sig` after ~0.5 s of data; the file must be finished in place."""
    out = tmp_path / "int.mcap"
    proc = subprocess.Popen([sys.executable, "-c", RECORDER, str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=preexec)
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            if int(line) >= 25:
                break
        proc.send_signal(sig)
        proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:  # never leave the child behind, never hang the suite
            proc.kill()
            proc.communicate()
    assert out.exists() and not out.with_name("int.mcap.partial").exists()
    with Session(out) as s:
        assert s.topics["/emg/raw"].message_count >= 26


def _reset_sigint() -> None:
    """The child starts from Python's own Ctrl-C handler, whatever the test runner set."""
    signal.signal(signal.SIGINT, signal.default_int_handler)


def _ignore_sigint() -> None:
    """As a shell starts `cmd &` in a script, or as some supervisors start services."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def test_sigint_finalises_cleanly(tmp_path: Path) -> None:
    _stop_and_check(tmp_path, signal.SIGINT, _reset_sigint)


def test_sigint_finalises_when_inherited_as_ignored(tmp_path: Path) -> None:
    _stop_and_check(tmp_path, signal.SIGINT, _ignore_sigint)


def test_sigterm_finalises(tmp_path: Path) -> None:
    _stop_and_check(tmp_path, signal.SIGTERM, _reset_sigint)
