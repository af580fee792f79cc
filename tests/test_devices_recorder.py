"""Recorder: cues, stalls and failures that do not stop the other streams."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from dexemg_cli.devices.base import Chunk
from dexemg_cli.devices.recorder import (
    Cue,
    CueRunner,
    Recorder,
    load_cues,
    record_session,
)
from dexemg_cli.errors import DexemgError
from dexemg_cli.session import Session, SessionWriter


def test_load_cues(tmp_path) -> None:
    path = tmp_path / "protocol.toml"
    path.write_text(
        '[[cue]]\nprompt = "Rest"\nlabel = "rest"\n\n'
        '[[cue]]\nprompt = "Grasp the mug"\nlabel = "grasp"\nobject_category = "cylinder"\n'
        'trial = 2\nphase = "reach"\n'
    )
    cues = load_cues(path)
    assert cues == [Cue("Rest", "rest"), Cue("Grasp the mug", "grasp", "cylinder", 2, "reach")]


@pytest.mark.parametrize(
    ("text", "message"),
    [("", "no \\[\\[cue\\]\\] entries"),
     ("[[cue]]\nlabel = 'rest'\n", r"cue\[0\].prompt is missing: expected a non-empty string$"),
     ("[[cue]]\nprompt='x'\nlabel='dance'\n", r'cue\[0\].label = "dance": expected one of "grasp"'),
     ("[[cue]]\nprompt='x'\nlabel='grasp'\nobject_category='car'\n",
      r'cue\[0\].object_category = "car": expected one of'),
     ("[[cue]]\nprompt='x'\nlabel='grasp'\ncolour=1\n",
      r"unknown key cue\[0\].colour; valid keys here: prompt, label"),
     ("[[cue]\n", "not valid TOML")],
)
def test_bad_cue_files(tmp_path, text: str, message: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(DexemgError, match=message):
        load_cues(path)
    with pytest.raises(DexemgError, match="does not exist"):
        load_cues(tmp_path / "missing.toml")


def test_cue_runner_turns_advances_into_segments() -> None:
    runner = CueRunner([Cue("a", "rest"), Cue("b", "grasp", "tiny", 1)])
    runner.begin(100)
    assert runner.current.prompt == "a" and runner.next.prompt == "b"
    assert runner.advance(250) == (100, 250, Cue("a", "rest"))
    assert runner.advance(400)[:2] == (250, 400)
    assert runner.current is None and runner.advance(500) is None


class NeutralMembers:
    """The `Source` members these test sources have nothing to say for."""

    dropped_samples = 0
    skeleton_name = ""
    full_scale_uV = None
    offsets = ()
    exhausted = False

    def info(self) -> dict:
        return {}


class PacedEmg(NeutralMembers):
    """A source that produces 500 Hz × 4 EMG in real time, optionally pausing or failing."""

    kind = "emg"

    def __init__(self, name: str, pause: tuple[float, float] | None = None,
                 fail_after_s: float | None = None) -> None:
        self.name, self.pause, self.fail_after_s = name, pause, fail_after_s
        self.sent = 0
        self.seq = 0
        self.stopped = False

    def start(self) -> None:
        self.t0 = time.monotonic()
        self.t0_ns = time.time_ns()

    def read(self, timeout_s: float) -> list[Chunk]:
        time.sleep(min(timeout_s, 0.02))
        elapsed = time.monotonic() - self.t0
        if self.fail_after_s is not None and elapsed > self.fail_after_s:
            raise DexemgError(f"{self.name} lost")
        if self.pause and self.pause[0] < elapsed < self.pause[1]:
            return []
        due = int(elapsed * 500)
        if due <= self.sent:
            return []
        idx = np.arange(self.sent, due)
        self.sent = due
        values = np.repeat(idx[:, None].astype(np.float32), 4, axis=1)
        t_ns = self.t0_ns + (idx * 2_000_000).astype(np.int64)
        self.seq += 1
        return [Chunk("emg", t_ns, values, 500.0, self.seq)]

    def stop(self) -> None:
        self.stopped = True


class PacedWrist(PacedEmg):
    kind = "wrist"

    def read(self, timeout_s: float) -> list[Chunk]:
        chunks = super().read(timeout_s)
        return [Chunk("wrist", c.t_ns, np.tile([0.0, 0.0, 0.0, 0, 0, 0, 1.0], (len(c.t_ns), 1)),
                      500.0, c.seq) for c in chunks]


def test_stall_is_reported_and_other_streams_continue(tmp_path) -> None:
    emg = PacedEmg("emg-dev")
    wrist = PacedWrist("wrist-dev", pause=(0.3, 1.2))
    for s in (emg, wrist):
        s.start()
    seen_stalled = []
    meta = {"session_id": "t", "subject_id": "s", "emg_sample_rate_hz": 500.0,
            "emg_channel_count": 4, "emg_units": "uV"}
    final = record_session(
        tmp_path / "stall.mcap", {"emg": emg, "wrist": wrist}, meta, duration_s=1.6,
        on_status=lambda st: seen_stalled.append(
            next(s for s in st.streams if s.name == "wrist").stalled),
        stall_s=0.4,
    )
    assert any(seen_stalled) and not seen_stalled[-1]  # stalled for a while, then resumed
    assert emg.stopped and wrist.stopped
    session = Session(tmp_path / "stall.mcap")
    _, samples = session.emg()
    np.testing.assert_array_equal(samples[:, 0], np.arange(len(samples)))  # EMG never paused
    assert len(samples) == emg.sent
    events = [m["event"] for _, m in session.json_messages("/recorder/events")]
    assert events == ["stalled", "resumed"]
    assert next(s for s in final.streams if s.name == "wrist").stalled is False


def test_failed_stream_does_not_stop_the_recording(tmp_path) -> None:
    emg = PacedEmg("emg-dev")
    wrist = PacedWrist("wrist-dev", fail_after_s=0.3)
    for s in (emg, wrist):
        s.start()
    meta = {"emg_sample_rate_hz": 500.0, "emg_channel_count": 4}
    final = record_session(tmp_path / "fail.mcap", {"emg": emg, "wrist": wrist}, meta,
                           duration_s=0.8)
    session = Session(tmp_path / "fail.mcap")
    assert len(session.emg()[1]) == emg.sent and emg.sent > 300
    summary = session.json_messages("/recorder/summary")[0][1]["streams"]
    assert summary["wrist"]["failed"] == "wrist-dev lost"
    assert next(s for s in final.streams if s.name == "wrist").failed


def test_cues_become_segments_and_end_the_recording(tmp_path) -> None:
    emg = PacedEmg("emg-dev")
    emg.start()
    cues = [Cue("rest", "rest"), Cue("grasp", "grasp", "sphere", 1)]
    path = tmp_path / "cues.mcap"
    with SessionWriter(path, metadata={"emg_channel_count": 4}) as writer:
        recorder = Recorder({"emg": emg}, writer, duration_s=5.0, cues=cues)

        def press() -> None:
            time.sleep(0.3)
            recorder.advance_cue()
            time.sleep(0.3)
            recorder.advance_cue()  # last cue closed: the protocol is done

        presser = threading.Thread(target=press)
        presser.start()
        started = time.monotonic()
        recorder.run()
        presser.join()
        assert time.monotonic() - started < 2.0
    segments = Session(path).segments()
    assert [(s.label, s.object_category, s.trial) for s in segments] == [
        ("rest", "", 0), ("grasp", "sphere", 1)]
    assert segments[0].end_ns == segments[1].start_ns
    assert 0.2e9 < segments[0].end_ns - segments[0].start_ns < 0.6e9


class ListSource(NeutralMembers):
    """Hands out prepared chunks, one per read."""

    kind = "emg"
    name = "list"

    def __init__(self, chunks: list[Chunk]) -> None:
        self.chunks = list(chunks)

    def start(self) -> None: ...

    def read(self, timeout_s: float) -> list[Chunk]:
        time.sleep(0.002)
        return [self.chunks.pop(0)] if self.chunks else []

    def stop(self) -> None: ...


def test_emg_messages_follow_the_grid_and_split_only_at_lost_samples(tmp_path) -> None:
    """Pulls of 7 samples with jittered stamps → 10-sample messages; a lost packet → new one."""
    rng = np.random.default_rng(1)
    t0 = 1_700_000_000_000_000_000
    idx = np.r_[np.arange(0, 496), np.arange(504, 1000)]  # samples 496–503 lost
    t = t0 + idx * 2_000_000
    chunks = []
    for k, start in enumerate(range(0, len(idx), 7)):
        sl = slice(start, start + 7)
        jitter = int(rng.integers(-1_500_000, 1_500_000))  # each pull shifted as a whole
        values = np.repeat(idx[sl, None].astype(np.float32), 4, axis=1)
        chunks.append(Chunk("emg", t[sl] + jitter, values, 500.0, k))
    path = tmp_path / "grid.mcap"
    with SessionWriter(path, metadata={"emg_channel_count": 4}) as writer:
        Recorder({"emg": ListSource(chunks)}, writer, duration_s=0.8).run()
    session = Session(path)
    stats = session.topics["/emg/raw"]
    assert stats.gaps == 1  # exactly the lost packet
    assert stats.message_count <= len(idx) / 10 + 3
    t_rec, samples = session.emg()
    np.testing.assert_array_equal(samples[:, 0], idx)  # every sample, in order
    after = int(np.flatnonzero(samples[:, 0] == 504)[0])
    assert abs(int(t_rec[after]) - (t0 + 504 * 2_000_000)) < 2_000_000  # re-anchored past the gap


def test_nan_samples_are_zeroed_and_a_rejected_chunk_fails_only_its_stream(tmp_path) -> None:
    t0 = 1_700_000_000_000_000_000
    good = np.ones((10, 4), np.float32)
    with_nan = good.copy()
    with_nan[3, 2] = np.nan
    t = t0 + np.arange(30) * 2_000_000
    emg = ListSource([Chunk("emg", t[:10], good, 500.0, 0),
                      Chunk("emg", t[10:20], with_nan, 500.0, 1),
                      Chunk("emg", t[20:30], np.ones((10, 5), np.float32), 500.0, 2)])
    wrist = PacedWrist("wrist-dev")
    wrist.start()
    path = tmp_path / "nan.mcap"
    with SessionWriter(path, metadata={"emg_channel_count": 4}) as writer:
        final = Recorder({"emg": emg, "wrist": wrist}, writer, duration_s=0.6).run()
    status = {s.name: s for s in final.streams}
    assert status["emg"].nonfinite_samples == 1
    assert "5 channels" in status["emg"].failed and not status["wrist"].failed
    session = Session(path)
    _, samples = session.emg()
    assert samples.shape == (20, 4) and samples[13, 2] == 0.0 and samples[13, 1] == 1.0
    assert len(session.wrist_poses().t_ns) > 200  # the wrist stream kept recording
    events = [m["event"] for _, m in session.json_messages("/recorder/events")]
    assert events == ["nonfinite", "failed"]


def test_timed_effort_cues_end_by_themselves_and_label_their_steady_part(tmp_path) -> None:
    from dexemg_cli.devices.effort_cues import effort_cue_name, effort_protocol

    emg = PacedEmg("emg-dev")
    emg.start()
    cues = [Cue("relax", "rest", duration_s=1.2, effort=0.0),
            Cue("squeeze", "grasp", phase="grasp", duration_s=1.5, effort=0.6)]
    path = tmp_path / "effort.mcap"
    with SessionWriter(path, metadata={"emg_channel_count": 4}) as writer:
        Recorder({"emg": emg}, writer, duration_s=10.0, cues=cues).run()
    with Session(path) as s:
        segments = s.segments()
        effort = s.grip_effort()
        rows = s.json_messages("/label/grip_effort")
    assert [(g.label, g.end_ns - g.start_ns) for g in segments] == [
        ("rest", 1_200_000_000), ("grasp", 1_500_000_000)]
    # 100 Hz ticks from 1 s after each cue to its end: 20 at rest, 50 squeezing
    assert np.sum(effort.effort == 0.0) == 20 and np.sum(effort.effort == 0.6) == 50
    assert effort.t_ns[0] == segments[0].start_ns + 1_000_000_000
    assert {row["cue"] for _, row in rows} == {"rest", "firm"}
    assert np.all(np.isnan(effort.force_n))  # a cued label has no measured force
    protocol = effort_protocol()
    assert [effort_cue_name(c.effort) for c in protocol[:6]] == [
        "rest", "light", "rest", "firm", "rest", "maximal"]
    assert sum(c.duration_s for c in protocol) == 95.0
