"""LSL sources end to end: real pylsl outlets on loopback → recorder → session file → reader."""

from __future__ import annotations

import threading
import time
import uuid

import numpy as np
import pylsl
import pytest

from dexemg_cli.devices.lsl import ChannelInfo, LslSource, open_lsl, parse_query, plan_layout
from dexemg_cli.devices.recorder import device_metadata, open_sources, record_session
from dexemg_cli.errors import DexemgError
from dexemg_cli.session import Session


def test_parse_query_builds_predicate() -> None:
    assert parse_query("type=EMG") == "type='EMG'"
    assert parse_query("name=Manus, type=MoCap") == "name='Manus' and type='MoCap'"
    assert parse_query("source_id=a&hostname=b") == "source_id='a' and hostname='b'"


@pytest.mark.parametrize(
    ("query", "message"),
    [("", "empty LSL query"), ("type", "KEY=VALUE"), ("colour=red", "unknown LSL query key"),
     ("name=it's", "quotes")],
)
def test_parse_query_rejects_bad_input(query: str, message: str) -> None:
    with pytest.raises(DexemgError, match=message):
        parse_query(query)


def _ch(n: int, unit: str = "", kind: str = "") -> list[ChannelInfo]:
    return [ChannelInfo("", kind, unit) for _ in range(n)]


def test_layout_units_and_shapes() -> None:
    assert plan_layout("emg", _ch(8, "millivolts")).scale == 1e3
    assert plan_layout("emg", _ch(8)).scale == 1.0
    with pytest.raises(DexemgError, match="unit 'furlongs'"):
        plan_layout("emg", _ch(8, "furlongs"))
    glove = plan_layout("keypoints", _ch(75, "mm"))
    assert (glove.skeleton, glove.nodes, glove.scale) == ("manus-25", 25, 1e-3)
    assert plan_layout("keypoints", _ch(84)).skeleton == "mediapipe-21"  # 21 × (x, y, z, conf)
    with pytest.raises(DexemgError, match="expected 75"):
        plan_layout("keypoints", _ch(10))
    wrist = plan_layout("wrist", _ch(8))
    assert list(wrist.columns) == list(range(7)) and wrist.confidence is not None
    with pytest.raises(DexemgError, match="wrist stream has 5 channels"):
        plan_layout("wrist", _ch(5))


def test_open_lsl_rejects_unknown_option() -> None:
    with pytest.raises(DexemgError, match="unknown LSL source options"):
        open_lsl("type=EMG", "emg", colour="red")


def test_missing_stream_is_a_clear_error() -> None:
    source = LslSource("emg", f"source_id=absent-{uuid.uuid4().hex}", resolve_timeout_s=0.3)
    with pytest.raises(DexemgError, match="no LSL stream matches"):
        source.start()


def _emg_outlet(source_id: str) -> pylsl.StreamOutlet:
    info = pylsl.StreamInfo("TestEMG", "EMG", 8, 500, "float32", source_id)
    channels = info.desc().append_child("channels")
    for i in range(8):
        ch = channels.append_child("channel")
        ch.append_child_value("label", f"EMG{i + 1}")
        ch.append_child_value("unit", "microvolts")
        ch.append_child_value("type", "EMG")
    return pylsl.StreamOutlet(info, chunk_size=10)


def _mocap_outlet(source_id: str) -> pylsl.StreamOutlet:
    info = pylsl.StreamInfo("TestTracker", "MoCap", 8, 100, "float32", source_id)
    channels = info.desc().append_child("channels")
    for label in ("PositionX", "PositionY", "PositionZ", "OrientationA", "OrientationB",
                  "OrientationC", "OrientationD", "Confidence"):
        ch = channels.append_child("channel")
        ch.append_child_value("label", label)
        ch.append_child_value("type", label)
        ch.append_child_value("unit", "meters" if label.startswith("Position") else "")
    return pylsl.StreamOutlet(info)


def _pusher(emg: pylsl.StreamOutlet, mocap: pylsl.StreamOutlet, seconds: float,
            pushed: dict, stop: threading.Event) -> None:
    """Push 500 Hz × 8 EMG (sample counter × 8 + channel) and a 100 Hz pose in real time."""
    t0 = time.monotonic()
    n_emg = n_pose = 0
    while not stop.is_set():
        target = min(time.monotonic() - t0, seconds)
        due = int(target * 500)
        if due > n_emg:
            idx = np.arange(n_emg, due)
            block = (idx[:, None] * 8 + np.arange(8)[None, :]).astype(np.float32)
            emg.push_chunk(block)
            n_emg = due
        due_pose = int(target * 100)
        while n_pose < due_pose:
            angle = 0.01 * n_pose
            # A pose rotating about z: quaternion (w, x, y, z) = (cos a/2, 0, 0, sin a/2).
            mocap.push_sample([0.1 * n_pose, 0.2, 0.3, np.cos(angle / 2), 0.0, 0.0,
                               np.sin(angle / 2), 1.0])
            n_pose += 1
        pushed["emg"], pushed["pose"] = n_emg, n_pose
        if target >= seconds:
            return
        time.sleep(0.005)


def test_lsl_end_to_end_recording(tmp_path) -> None:
    """EMG at 500 Hz × 8 and a MoCap tracker, recorded to MCAP: no sample lost, clocks mapped."""
    tag = uuid.uuid4().hex
    emg_outlet, mocap_outlet = _emg_outlet(f"emg-{tag}"), _mocap_outlet(f"trk-{tag}")
    specs = {"emg": f"lsl:source_id=emg-{tag}", "wrist": f"lsl:source_id=trk-{tag}"}
    sources = open_sources(specs, emg={"correction_interval_s": 0.3},
                           wrist={"correction_interval_s": 0.3})
    meta = device_metadata(specs, sources, subject_id="s01", session_id="lsl-test")
    assert meta["source"] == "lsl" and meta["emg_sample_rate_hz"] == 500.0
    assert meta["emg_channel_count"] == 8
    assert "clock_offset_s" in meta["devices"]["emg"]
    assert abs(meta["devices"]["emg"]["clock_offset_s"]) < 0.05  # same host: near zero

    pushed: dict = {}
    stop = threading.Event()
    pusher = threading.Thread(target=_pusher, args=(emg_outlet, mocap_outlet, 1.6, pushed, stop))
    wall_start_ns = time.time_ns()
    pusher.start()
    out = tmp_path / "lsl.mcap"
    final = record_session(out, sources, meta, duration_s=2.2)
    stop.set()
    pusher.join()
    wall_end_ns = time.time_ns()

    session = Session(out)
    t_ns, samples = session.emg()
    assert samples.shape == (pushed["emg"], 8)
    counter = samples[:, 0] / 8
    np.testing.assert_array_equal(counter, np.arange(pushed["emg"]))  # none lost, in order
    np.testing.assert_array_equal(samples[:, 3] - samples[:, 0], 3.0)  # channel order kept
    assert wall_start_ns - 100_000_000 < t_ns[0] < t_ns[-1] < wall_end_ns  # on the host clock
    assert session.metadata["devices"]["emg"]["lsl_type"] == "EMG"
    messages = session.topics["/emg/raw"].message_count
    assert messages <= pushed["emg"] / 10 + 10  # ~20 ms (10-sample) messages, not per pull

    poses = session.wrist_poses()
    assert len(poses.t_ns) == pushed["pose"]
    np.testing.assert_allclose(poses.position_m[:, 0], 0.1 * np.arange(pushed["pose"]), atol=1e-4)
    angle = 0.01 * np.arange(pushed["pose"])
    np.testing.assert_allclose(poses.orientation_xyzw[:, 2], np.sin(angle / 2), atol=1e-5)
    np.testing.assert_allclose(poses.orientation_xyzw[:, 3], np.cos(angle / 2), atol=1e-5)

    clock = session.json_messages("/devices/clock")
    assert sum(1 for _, m in clock if m["stream"] == "emg") >= 3  # refreshed periodically
    emg_status = next(s for s in final.streams if s.name == "emg")
    assert emg_status.dropped_samples == 0 and emg_status.samples == pushed["emg"]
    assert emg_status.quality is not None and emg_status.quality.rms_uV.shape == (8,)


def test_open_lsl_accepts_the_teleop_clock_option() -> None:
    """teleop passes its clock to every source; live sources stamp on the host clock."""
    source = open_lsl("type=EMG", "emg", clock=object(), correction_interval_s=1.0)
    assert isinstance(source, LslSource) and source.correction_interval_s == 1.0


def test_lsl_glove_keypoints_with_confidence_and_mm(tmp_path) -> None:
    """A 25-node glove stream in millimetres with a Confidence channel per node."""
    tag = uuid.uuid4().hex
    info = pylsl.StreamInfo("TestGlove", "MoCap", 100, 90, "float32", f"glove-{tag}")
    channels = info.desc().append_child("channels")
    for node in range(25):
        for axis in ("X", "Y", "Z", "Confidence"):
            ch = channels.append_child("channel")
            ch.append_child_value("label", f"node{node}_{axis}")
            kind = "Confidence" if axis == "Confidence" else f"Position{axis}"
            ch.append_child_value("type", kind)
            if axis != "Confidence":
                ch.append_child_value("unit", "millimeters")
    outlet = pylsl.StreamOutlet(info)
    sources = open_sources({"glove": f"lsl:source_id=glove-{tag}"})
    frame = np.zeros((25, 4), np.float32)
    frame[:, 0] = np.arange(25) * 10.0  # x = 10 mm per node
    frame[:, 3] = 1.0
    frame[7, 3] = 0.0  # node 7 not tracked
    for _ in range(20):
        outlet.push_sample(frame.ravel())
    out = tmp_path / "glove.mcap"
    record_session(out, sources, {"session_id": "glove"}, duration_s=0.6)
    frames = Session(out).keypoints()
    assert frames.skeleton == "manus-25" and frames.positions_m.shape == (20, 25, 3)
    expected_x = np.arange(25) * 0.01
    expected_x[7] = 0.0  # untracked nodes are stored as zeros with valid = False
    np.testing.assert_allclose(frames.positions_m[0, :, 0], expected_x, atol=1e-6)
    assert frames.valid[:, 7].sum() == 0 and frames.valid[:, 8].all()
