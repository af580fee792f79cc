"""Recorder: cues, stalls and failures that do not stop the other streams."""

from __future__ import annotations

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


class CountedEmg(NeutralMembers):
    """500 Hz × 4 EMG, 10 samples a read, driven by counts rather than the clock: after
    `stop_after` samples it asks the recorder to stop (a backstop for a test whose recording
    should have ended otherwise), and `on_read(self)` runs before every read."""

    kind = "emg"
    name = "counted"

    def __init__(self, stop_after: int = 100_000, on_read=None) -> None:
        self.recorder: Recorder | None = None
        self.stop_after, self.on_read = stop_after, on_read
        self.sent = self.seq = 0
        self.producing = True
        self.backstop_used = False

    def start(self) -> None:
        self.t0_ns = time.time_ns()

    def read(self, timeout_s: float) -> list[Chunk]:
        time.sleep(0.002)  # yield to the recorder; the counts, not this, drive the test
        if self.on_read is not None:
            self.on_read(self)
        if self.sent >= self.stop_after and self.recorder is not None:
            self.backstop_used = True
            self.recorder.request_stop()
        if not self.producing:
            return []
        idx = np.arange(self.sent, self.sent + 10)
        self.sent += 10
        self.seq += 1
        return [Chunk("emg", self.t0_ns + idx * 2_000_000,
                      np.repeat(idx[:, None].astype(np.float32), 4, axis=1), 500.0, self.seq)]

    def stop(self) -> None: ...


class CountedWrist(NeutralMembers):
    """A wrist tracker that fails on its `fail_on`-th read, noting how much EMG had been read
    by then."""

    kind = "wrist"
    name = "wrist-dev"

    def __init__(self, emg: CountedEmg, fail_on: int) -> None:
        self.emg, self.fail_on = emg, fail_on
        self.reads = 0
        self.emg_sent_at_failure: int | None = None

    def start(self) -> None: ...

    def read(self, timeout_s: float) -> list[Chunk]:
        time.sleep(0.002)
        self.reads += 1
        if self.reads >= self.fail_on:
            if self.emg_sent_at_failure is None:
                self.emg_sent_at_failure = self.emg.sent
            raise DexemgError(f"{self.name} lost")
        t_ns = np.array([time.time_ns()], np.int64)
        return [Chunk("wrist", t_ns, np.array([[0.0, 0.0, 0.0, 0, 0, 0, 1.0]]), 500.0,
                      self.reads)]

    def stop(self) -> None: ...


def test_failed_stream_does_not_stop_the_recording(tmp_path) -> None:
    """The wrist fails after 5 reads; the EMG goes on (counted: 200 more samples after the
    failure, then the test stops the recording) and every EMG sample reaches the file."""
    def stop_200_after_failure(emg: CountedEmg) -> None:
        if wrist.emg_sent_at_failure is not None:
            emg.stop_after = min(emg.stop_after, wrist.emg_sent_at_failure + 200)

    emg = CountedEmg(on_read=stop_200_after_failure)
    wrist = CountedWrist(emg, fail_on=5)
    emg.start()
    path = tmp_path / "fail.mcap"
    with SessionWriter(path, metadata={"emg_sample_rate_hz": 500.0,
                                       "emg_channel_count": 4}) as writer:
        recorder = Recorder({"emg": emg, "wrist": wrist}, writer)
        emg.recorder = recorder
        final = recorder.run()
    session = Session(path)
    assert wrist.emg_sent_at_failure is not None
    assert len(session.emg()[1]) == emg.sent >= wrist.emg_sent_at_failure + 200
    summary = session.json_messages("/recorder/summary")[0][1]["streams"]
    assert summary["wrist"]["failed"] == "wrist-dev lost"
    assert summary["emg"]["samples"] == emg.sent
    assert next(s for s in final.streams if s.name == "wrist").failed


def test_cues_become_segments_and_end_the_recording(tmp_path) -> None:
    """The cue key is pressed after 100 samples and again after 200 (once the first press is
    applied); closing the last cue ends the recording. No duration and no clock windows: the
    order of the presses and the segment bounds, and the sample counts, are what is checked."""
    pressed_ns: list[int] = []

    def press_on_counts(emg: CountedEmg) -> None:
        recorder = emg.recorder
        if recorder is None or not emg.producing:
            return
        if not pressed_ns and emg.sent >= 100:
            pressed_ns.append(time.time_ns())
            recorder.advance_cue()
        elif len(pressed_ns) == 1 and emg.sent >= 200 and recorder.cues.current is not None \
                and recorder.cues.current.label == "grasp":  # the first press was applied
            pressed_ns.append(time.time_ns())
            emg.producing = False  # nothing more after the last cue: the count is exact
            recorder.advance_cue()  # last cue closed: the protocol is done

    emg = CountedEmg(stop_after=50_000, on_read=press_on_counts)
    emg.start()
    cues = [Cue("rest", "rest"), Cue("grasp", "grasp", "sphere", 1)]
    path = tmp_path / "cues.mcap"
    with SessionWriter(path, metadata={"emg_channel_count": 4}) as writer:
        recorder = Recorder({"emg": emg}, writer, cues=cues)
        emg.recorder = recorder
        recorder.run()
    assert not emg.backstop_used  # the protocol ended the recording
    assert len(pressed_ns) == 2
    session = Session(path)
    assert len(session.emg()[1]) == emg.sent
    segments = session.segments()
    assert [(s.label, s.object_category, s.trial) for s in segments] == [
        ("rest", "", 0), ("grasp", "sphere", 1)]
    assert segments[0].end_ns == segments[1].start_ns
    # each segment closes at the press that ended it, once the recorder applied it
    assert segments[0].start_ns <= pressed_ns[0] <= segments[0].end_ns <= pressed_ns[1]
    assert pressed_ns[1] <= segments[1].end_ns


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


class MemoryWriter:
    """A RecordingWriter that is not a SessionWriter: the recorder needs only these calls."""

    def __init__(self) -> None:
        self.emg: list[tuple[int, np.ndarray, float]] = []
        self.json: list[tuple[str, int, dict]] = []

    def write_emg(self, t0_ns: int, samples_uV: np.ndarray, sample_rate_hz: float) -> None:
        self.emg.append((t0_ns, np.array(samples_uV), sample_rate_hz))

    def write_keypoints_batch(self, t_ns: np.ndarray, positions_m: np.ndarray,
                              valid: np.ndarray | None, skeleton: str = "manus-25") -> None:
        raise AssertionError("no glove in this recording")

    def write_wrist_pose_batch(self, t_ns: np.ndarray, position_m: np.ndarray,
                               orientation_xyzw: np.ndarray) -> None:
        raise AssertionError("no wrist tracker in this recording")

    def write_segment(self, start_ns: int, end_ns: int, label: str, object_category: str = "",
                      trial: int = 0, phase: str = "") -> None:
        raise AssertionError("no cues in this recording")

    def write_json(self, topic: str, t_ns: int, payload: dict) -> None:
        self.json.append((topic, t_ns, payload))

    def write_grip_effort_batch(self, t_ns: np.ndarray, effort: np.ndarray,
                                force_n: np.ndarray | None = None, cue=None) -> None:
        raise AssertionError("no cues in this recording")


def test_an_outside_writer_receives_every_sample() -> None:
    t0 = 1_700_000_000_000_000_000
    idx = np.arange(300)
    t = t0 + idx * 2_000_000
    values = np.repeat(idx[:, None].astype(np.float32), 4, axis=1)
    chunks = [Chunk("emg", t[s:s + 30], values[s:s + 30], 500.0, k)
              for k, s in enumerate(range(0, len(idx), 30))]
    writer = MemoryWriter()
    Recorder({"emg": ListSource(chunks)}, writer, duration_s=1.0).run()  # ~10 reads of 2 ms
    samples = np.concatenate([s for _, s, _ in writer.emg])
    np.testing.assert_array_equal(samples[:, 0], idx)  # every sample, in order
    assert writer.emg[0][0] == t0 and {rate for *_, rate in writer.emg} == {500.0}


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
