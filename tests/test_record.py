"""`dexemg record`: option parsing, clear errors (exit 2), and a live LSL recording via the CLI."""

from __future__ import annotations

import threading
import time
import uuid

import numpy as np
import pylsl
import pytest
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.commands.record import parse_protocol
from dexemg_cli.durations import parse_duration_s
from dexemg_cli.errors import DexemgError
from dexemg_cli.session import Session

runner = CliRunner()


@pytest.mark.parametrize(
    ("text", "seconds"),
    [("90s", 90.0), ("5m", 300.0), ("1h", 3600.0), ("1m30s", 90.0), ("2.5", 2.5),
     ("500ms", 0.5), ("1h 2m", 3720.0), ("10min", 600.0)],
)
def test_parse_duration(text: str, seconds: float) -> None:
    assert parse_duration_s(text) == pytest.approx(seconds)


@pytest.mark.parametrize("text", ["", "abc", "5x", "-3s", "0s", "5m abc", "m"])
def test_parse_duration_rejects(text: str) -> None:
    with pytest.raises(DexemgError, match="bad duration"):
        parse_duration_s(text)


def test_parse_protocol() -> None:
    assert parse_protocol("grasp, rotate,free") == ("grasp", "rotate", "free")
    with pytest.raises(DexemgError, match="bad protocol"):
        parse_protocol("grasp,juggle")


@pytest.mark.parametrize(
    ("args", "message"),
    [(["--duration", "soon"], "bad duration"),
     (["--protocol", "dance"], "bad protocol"),
     (["--source", "magic"], "--source must be synthetic or devices"),
     (["--source", "devices"], "needs at least one of --emg"),
     (["--emg", "bogus:x"], "unknown source 'bogus:x'"),
     (["--emg", "lsl:colour=red"], "unknown LSL query key"),
     (["--glove", "gforce"], "EMG only"),
     (["--hand", "middle"], "--hand must be right or left"),
     (["--preset", "tiny"], "unknown preset"),
     (["--preset", "benchmark"], "writes a folder"),
     (["--emg", "lsl:type=EMG", "--cues", "missing.toml"], "cue file missing.toml"),
     (["--source", "synthetic", "--emg", "lsl:type=EMG"], "drop --source synthetic")],
)
def test_bad_options_exit_2(tmp_path, monkeypatch, args: list[str], message: str) -> None:
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, ["record", *args, "-o", str(tmp_path / "x.mcap")])
    assert result.exit_code == 2, result.output
    assert message in result.output.replace("\n", " ")
    assert not (tmp_path / "x.mcap").exists()


def test_refuses_to_overwrite(tmp_path) -> None:
    out = tmp_path / "exists.mcap"
    out.write_bytes(b"keep")
    result = runner.invoke(app, ["record", "--emg", "lsl:type=EMG", "-o", str(out)])
    assert result.exit_code == 2 and "already exists" in result.output
    assert out.read_bytes() == b"keep"


def test_missing_lsl_stream_exit_2(tmp_path) -> None:
    tag = uuid.uuid4().hex
    result = runner.invoke(app, ["record", "--emg", f"lsl:source_id=none-{tag}",
                                 "-o", str(tmp_path / "x.mcap")])
    assert result.exit_code == 2 and "no LSL stream matches" in result.output


def test_record_lsl_through_cli(tmp_path) -> None:
    """A real EMG outlet, recorded with --duration and --cues via the command line."""
    tag = uuid.uuid4().hex
    info = pylsl.StreamInfo("CliEMG", "EMG", 8, 500, "float32", f"cli-{tag}")
    outlet = pylsl.StreamOutlet(info, chunk_size=10)
    stop = threading.Event()
    sent = [0]

    def push() -> None:
        t0 = time.monotonic()
        while not stop.is_set():
            due = int((time.monotonic() - t0) * 500)
            if due > sent[0]:
                idx = np.arange(sent[0], due, dtype=np.float32)
                outlet.push_chunk(np.repeat(idx[:, None], 8, axis=1))
                sent[0] = due
            time.sleep(0.004)

    cues = tmp_path / "protocol.toml"
    cues.write_text('[[cue]]\nprompt = "Relax"\nlabel = "rest"\n')
    pusher = threading.Thread(target=push)
    pusher.start()
    out = tmp_path / "cli.mcap"
    try:
        result = runner.invoke(app, [
            "record", "--emg", f"lsl:source_id=cli-{tag}", "--duration", "1.2s",
            "--cues", str(cues), "--subject", "S07", "-o", str(out)])
    finally:
        stop.set()
        pusher.join()
    assert result.exit_code == 0, result.output
    session = Session(out)
    _, samples = session.emg()
    assert len(samples) > 400
    np.testing.assert_array_equal(samples[:, 0], np.arange(samples[0, 0], samples[0, 0]
                                                           + len(samples)))
    assert session.metadata["source"] == "lsl" and session.metadata["subject_id"] == "S07"
    assert [s.label for s in session.segments()] == ["rest"]  # the open cue closed at the end


def test_record_synthetic_one_minute(tmp_path) -> None:
    pytest.importorskip("dexemg_cli.synth")
    out = tmp_path / "s.mcap"
    result = runner.invoke(app, ["record", "--source", "synthetic", "--duration", "1m",
                                 "--seed", "7", "--hand", "left", "-o", str(out)])
    assert result.exit_code == 0, result.output
    session = Session(out)
    assert session.duration_s == pytest.approx(60.0, abs=1.0)
    assert session.metadata["source"] == "synthetic"
    assert session.metadata["hand_side"] == "left"
    assert session.emg_channel_count == 8
    again = runner.invoke(app, ["record", "--duration", "1m", "-o", str(out)])
    assert again.exit_code == 2 and "already exists" in again.output


def _lsl_outlet(tag: str):
    """A live 8-channel EMG outlet at 500 Hz pushed from a thread; returns (stop, thread)."""
    info = pylsl.StreamInfo("SigEMG", "EMG", 8, 500, "float32", f"sig-{tag}")
    outlet = pylsl.StreamOutlet(info, chunk_size=10)
    stop = threading.Event()

    def push() -> None:
        t0, sent = time.monotonic(), 0
        while not stop.is_set():
            due = int((time.monotonic() - t0) * 500)
            if due > sent:
                outlet.push_chunk(np.zeros((due - sent, 8), np.float32))
                sent = due
            time.sleep(0.004)

    thread = threading.Thread(target=push)
    thread.start()
    return stop, thread


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_device_recording_stops_cleanly_with_sigint_ignored(tmp_path, sig: str) -> None:
    """Started as a script's `dexemg record … &` would be (SIGINT ignored), Ctrl-C and SIGTERM
    still finish the file; a second recorder on the same path meanwhile refuses."""
    import os
    import signal
    import subprocess
    import sys

    tag = uuid.uuid4().hex
    stop, pusher = _lsl_outlet(tag)
    out = tmp_path / "live.mcap"
    partial = tmp_path / "live.mcap.partial"
    cmd = [sys.executable, "-m", "dexemg_cli.cli", "-q", "record", "--emg",
           f"lsl:source_id=sig-{tag}", "-o", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        # Recording, with EMG on disk: the header and first chunk are ~4 kB, and each 0.5 s
        # flush adds ~0.9 kB of these (well-compressed) zeros, so past 6 kB more than a
        # second of samples has been written. (20 kB took 11 s of waiting.)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and proc.poll() is None and (
                not partial.exists() or partial.stat().st_size < 6_000):
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()
        second = runner.invoke(app, ["record", "--emg", f"lsl:source_id=sig-{tag}",
                                     "--force", "-o", str(out)])
        assert second.exit_code == 2 and "another process is writing" in second.output
        os.kill(proc.pid, getattr(signal, sig))
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:  # never leave the recorder running, never hang
            proc.kill()
            proc.communicate()
        stop.set()
        pusher.join()
    assert proc.returncode == 0, err
    assert out.exists() and not partial.exists()
    with Session(out) as s:
        assert s.topics["/emg/raw"].sample_count > 100


def test_stale_partial_is_kept(tmp_path) -> None:
    """A crash's partial is refused without --force and set aside (not deleted) with it."""
    out = tmp_path / "s.mcap"
    partial = tmp_path / "s.mcap.partial"
    partial.write_bytes(b"\x89MCAP0\r\n crashed recording")
    result = runner.invoke(app, ["record", "--duration", "1s", "-o", str(out)])
    assert result.exit_code == 2
    assert f"dexemg doctor {partial} --recover" in result.output.replace("\n", "")
    assert partial.read_bytes() == b"\x89MCAP0\r\n crashed recording" and not out.exists()
    result = runner.invoke(app, ["record", "--duration", "1s", "--force", "-o", str(out)])
    assert result.exit_code == 0, result.output
    aside = tmp_path / "s.1.mcap.partial"
    assert aside.read_bytes() == b"\x89MCAP0\r\n crashed recording"
    assert out.exists() and not partial.exists()


def test_record_warns_when_emg_arrives_slower_than_declared(tmp_path) -> None:
    """A real outlet declaring 500 Hz that sends 250 samples a second, one channel flat:
    a one-line warning each, in /recorder/events and the recorder summary; the file is kept."""
    tag = uuid.uuid4().hex
    info = pylsl.StreamInfo("SlowEMG", "EMG", 8, 500, "float32", f"slow-{tag}")
    outlet = pylsl.StreamOutlet(info, chunk_size=5)
    stop = threading.Event()
    rng = np.random.default_rng(0)

    def push() -> None:
        t0, sent = time.monotonic(), 0
        while not stop.is_set():
            due = int((time.monotonic() - t0) * 250)  # the device really runs at 250 Hz
            if due > sent:
                x = rng.normal(0, 30, (due - sent, 8)).astype(np.float32)
                x[:, 2] = 0.0  # ch3: electrode off
                outlet.push_chunk(x)
                sent = due
            time.sleep(0.004)

    pusher = threading.Thread(target=push)
    pusher.start()
    out = tmp_path / "slow.mcap"
    try:
        result = runner.invoke(app, ["record", "--emg", f"lsl:source_id=slow-{tag}",
                                     "--duration", "2s", "-o", str(out)])
    finally:
        stop.set()
        pusher.join()
    assert result.exit_code == 0, result.output
    with Session(out) as s:
        events = [p["message"] for _, p in s.json_messages("/recorder/events")
                  if p["event"] == "signal"]
        (_, summary), = s.json_messages("/recorder/summary")
    assert any("by its timestamps but declares 500 Hz" in e for e in events), events
    assert any("EMG stuck: ch3 at 0 µV" in e for e in events), events
    signal = summary["streams"]["emg"]["signal"]
    assert 200 < signal["measured_rate_hz"] < 300 and not signal["rate_ok"]
    assert signal["stuck_channels"] == [3]


# ------------------------------------------------------------------------------ grip effort
@pytest.mark.parametrize("physiology", ["v1", "v2"])
def test_synthetic_recording_carries_the_effort_label_through_retarget(tmp_path,
                                                                       physiology) -> None:
    from dexemg_cli.retarget.pipeline import retarget_session

    out = tmp_path / "s.mcap"
    r = runner.invoke(app, ["record", "--source", "synthetic", "--duration", "8s", "--protocol",
                            "grasp", "--physiology", physiology, "-o", str(out)])
    assert r.exit_code == 0, r.output
    with Session(out) as s:
        effort = s.grip_effort()
        kp_t = s.keypoints().t_ns
        meta = s.metadata["synthetic"]
    max_grip = meta["max_grip_force_n"]
    assert 50.0 < max_grip < 150.0
    # one label per glove tick (dropped glove frames included), on the glove's grid
    assert len(effort.t_ns) == 8 * 90 and set(kp_t) <= set(effort.t_ns)
    assert effort.effort.min() == 0.0 and 0.02 < effort.effort.max() <= 1.0  # rest and grasp
    np.testing.assert_allclose(effort.effort, np.clip(effort.force_n / max_grip, 0, 1),
                               atol=1e-5)
    labelled = tmp_path / "s.retargeted.mcap"
    retarget_session(out, labelled)
    with Session(labelled) as s:
        again = s.grip_effort()
        assert s.has_topic("/robot/joint_targets")
    np.testing.assert_array_equal(again.t_ns, effort.t_ns)
    np.testing.assert_array_equal(again.effort, effort.effort)


def test_old_sessions_without_effort_stay_valid(tmp_path) -> None:
    from tests._emg_sessions import make_session

    path = make_session(tmp_path / "old.mcap", 0, duration_s=2.0)
    with Session(path) as s:
        assert s.grip_effort() is None


def test_record_cues_effort_with_the_synthetic_operator(tmp_path) -> None:
    from dexemg_cli.devices.effort_cues import effort_protocol

    out = tmp_path / "cued.mcap"
    r = runner.invoke(app, ["record", "--cues", "effort", "--physiology", "v2", "-o", str(out)])
    assert r.exit_code == 0, r.output
    cues = effort_protocol()
    with Session(out) as s:
        effort = s.grip_effort()
        segments = s.segments()
        rows = s.json_messages("/label/grip_effort")
        t_emg, emg = s.emg()
    assert s.duration_s == pytest.approx(95.0, abs=0.05)
    assert [(g.label, g.phase) for g in segments[:2]] == [("rest", "rest"), ("grasp", "light")]
    assert len(segments) == len(cues) == 19
    assert {row["cue"] for _, row in rows} == {"rest", "light", "firm", "maximal"}
    # only each cue's steady part is labelled (from 1 s after the cue), so transitions mask
    first_hold = segments[1]
    held = effort.t_ns[(effort.t_ns >= first_hold.start_ns) & (effort.t_ns < first_hold.end_ns)]
    assert held[0] >= first_hold.start_ns + 10**9 and len(held) == 4 * 90
    # the operator follows the cues: force rises with the cued level, EMG with it
    force = {lv: effort.force_n[effort.effort == lv].mean() for lv in (0.0, 0.3, 0.6, 1.0)}
    assert force[0.0] < 0.1 < force[0.3] < force[0.6] < force[1.0]
    rms = []
    for g in segments[1:7:2]:
        sel = (t_emg >= g.start_ns + 10**9) & (t_emg < g.end_ns)
        rms.append(float(np.sqrt((emg[sel] ** 2).mean())))
    assert rms[0] < rms[1] < rms[2]


def test_record_cues_for_synthetic_need_timed_effort_cues(tmp_path) -> None:
    cues = tmp_path / "protocol.toml"
    cues.write_text('[[cue]]\nprompt = "Relax"\nlabel = "rest"\n')
    r = runner.invoke(app, ["record", "--cues", str(cues), "-o", str(tmp_path / "x.mcap")])
    assert r.exit_code == 2 and "timed grip-effort cues only" in r.output
    r = runner.invoke(app, ["record", "--cues", "effort", "--protocol", "grasp",
                            "-o", str(tmp_path / "x.mcap")])
    assert r.exit_code == 2 and "give one" in r.output
