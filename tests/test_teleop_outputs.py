"""Robot outputs: the LSL outlet read by a real pylsl inlet, the none output, the MCAP log."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pylsl
import pytest

from dexemg_cli.clock import SimulatedClock
from dexemg_cli.errors import DexemgError
from dexemg_cli.hands import wave22
from dexemg_cli.session import Session
from dexemg_cli.teleop.config import load_config
from dexemg_cli.teleop.outputs import LSL_JOINT_STREAM_TYPE, LslOutput, NoneOutput, open_output
from dexemg_cli.teleop.runner import TeleopOptions, build_loop
from tests.teleop_support import write_checkpoint, write_session

NAMES = wave22.joint_names("right")


def _resolve(source_id: str) -> pylsl.StreamInlet:
    found = pylsl.resolve_byprop("source_id", source_id, 1, 5.0)
    assert found, f"LSL stream {source_id} not found on loopback"
    inlet = pylsl.StreamInlet(found[0], max_buflen=10)
    inlet.open_stream(5.0)
    return inlet


def test_lsl_outlet_is_received_by_a_real_inlet_with_joint_labels():
    out = LslOutput(NAMES, rate_hz=50.0, source_id=f"dexemg-test-{time.time_ns()}")
    inlet = _resolve(out.source_id)
    pose_inlet = _resolve(out.source_id + "-pose")
    info = inlet.info()
    assert info.type() == LSL_JOINT_STREAM_TYPE
    assert info.channel_count() == 22
    ch = info.desc().child("channels").child("channel")
    labels = []
    for _ in range(22):
        labels.append(ch.child_value("label"))
        ch = ch.next_sibling()
    assert tuple(labels) == NAMES
    time.sleep(0.2)  # let the inlet's data connection settle before pushing
    rng = np.random.default_rng(0)
    sent = rng.uniform(-0.3, 1.0, (20, 22))
    pose = np.eye(4)
    pose[:3, 3] = (0.1, 0.2, 0.3)
    t0 = time.time_ns()
    for i, q in enumerate(sent):
        out.send(t0 + i * 20_000_000, NAMES, q, pose)
    received, stamps = [], []
    deadline = time.time() + 5.0
    while len(received) < 20 and time.time() < deadline:
        chunk, ts = inlet.pull_chunk(timeout=0.5)
        received.extend(chunk)
        stamps.extend(ts)
    assert len(received) == 20
    np.testing.assert_allclose(np.array(received), sent, atol=1e-6)  # float32 on the wire
    np.testing.assert_allclose(np.diff(stamps), 0.02, atol=1e-4)
    poses, _ = pose_inlet.pull_chunk(timeout=2.0, max_samples=20)
    assert len(poses) >= 1
    np.testing.assert_allclose(poses[0], [0.1, 0.2, 0.3, 1, 0, 0, 0], atol=1e-6)  # A = w
    out.close()


def test_open_output_names():
    assert isinstance(open_output("none", NAMES, 50.0), NoneOutput)
    with pytest.raises(DexemgError, match="unknown robot output"):
        open_output("ros", NAMES, 50.0)


def test_log_records_commands_stats_and_inputs(tmp_path):
    session = write_session(tmp_path / "s.mcap", duration_s=1.0)
    ckpt = write_checkpoint(tmp_path / "m.pt")
    log = tmp_path / "log.mcap"
    opts = TeleopOptions(model=ckpt, emg=f"replay:{session}", wrist=f"replay:{session}",
                         log=log, config=load_config(safety__collision_check=False))
    summary = build_loop(opts, clock=SimulatedClock(), output=NoneOutput()).run()
    s = Session(log)
    assert s.metadata["teleop"]["mode"] == "stream"
    assert s.metadata["hand_side"] == "right"
    cmd = s.joint_positions("/teleop/command")
    assert len(cmd.t_ns) == summary.ticks
    assert list(cmd.names) == list(NAMES)
    stats = s.json_messages("/teleop/stats")
    assert len(stats) == summary.ticks
    assert [p["tick"] for _, p in stats] == list(range(summary.ticks))
    with_data = [p for _, p in stats if p["samples"]]
    assert all(p["latency_ms"] is not None and p["latency_ms"] >= 0 for p in with_data)
    assert {p["state"] for _, p in stats} <= {"waiting", "ok"}
    assert len(s.wrist_poses().t_ns) > 0
    # Never overwrite without force.
    with pytest.raises(DexemgError, match="already exists"):
        build_loop(opts, clock=SimulatedClock(), output=NoneOutput())


def test_sim_output_tracks_the_commands_in_mujoco(tmp_path):
    session = write_session(tmp_path / "s.mcap", duration_s=2.0)
    ckpt = write_checkpoint(tmp_path / "m.pt")
    from dexemg_cli.sim.robot import SimRobot

    out = SimRobot(scene="default", realtime=True)
    opts = TeleopOptions(model=ckpt, emg=f"replay:{session}", wrist=f"replay:{session}",
                         calibrate_wrist=True, config=load_config(safety__collision_check=False))
    loop = build_loop(opts, clock=SimulatedClock(), output=out)
    summary = loop.run()
    assert out.commands == summary.ticks
    assert abs(out.sim_time_s - (summary.ticks - 1) * 0.02) < 0.011  # physics followed t_ns
    measured = out.joint_positions()
    err = max(abs(measured[n] - q) for n, q in zip(NAMES, loop.safety.command_rad, strict=True))
    assert err < 0.02  # the position servos hold the commanded pose
    out.close()


def test_hand_pose_round_trips_through_a_real_lsl_outlet_and_the_lsl_wrist_source():
    """The teleop pose outlet and the LSL wrist source share one quaternion convention: a pose
    sent is the pose read back (through liblsl on loopback), not one rotated by a swapped w."""
    from scipy.spatial.transform import Rotation

    from dexemg_cli.devices.lsl import LslSource, mocap_to_pose, pose_to_mocap

    rng = np.random.default_rng(1)
    quats = Rotation.random(5, random_state=2).as_quat()  # x, y, z, w
    quats[quats[:, 3] < 0] *= -1
    positions = rng.uniform(-0.5, 0.5, (5, 3))
    p, q = mocap_to_pose(pose_to_mocap(positions, quats))  # the pair are inverses
    np.testing.assert_array_equal(p, positions)
    np.testing.assert_array_equal(q, quats)
    np.testing.assert_array_equal(pose_to_mocap(positions, quats)[:, 3], quats[:, 3])  # A = w

    out = LslOutput(NAMES, rate_hz=50.0, source_id=f"dexemg-pose-{time.time_ns()}")
    src = LslSource("wrist", f"source_id={out.source_id}-pose", resolve_timeout_s=5.0)
    src.start()
    try:
        time.sleep(0.2)  # let the inlet's data connection settle before pushing
        t0 = time.time_ns()
        for i, (pos, quat) in enumerate(zip(positions, quats, strict=True)):
            T = np.eye(4)
            T[:3, :3] = Rotation.from_quat(quat).as_matrix()
            T[:3, 3] = pos
            out.send(t0 + i * 20_000_000, NAMES, np.zeros(22), T)
        values = []
        deadline = time.time() + 5.0
        while sum(len(v) for v in values) < 5 and time.time() < deadline:  # samples, not chunks
            values += [c.values for c in src.read(0.5)]
        got = np.concatenate(values)
    finally:
        src.stop()
        out.close()
    assert got.shape == (5, 7)
    np.testing.assert_allclose(got[:, :3], positions, atol=1e-6)  # float32 on the wire
    np.testing.assert_allclose(got[:, 3:], quats, atol=1e-6)


def test_hostile_lsl_emg_never_puts_a_nan_on_the_lsl_joint_stream():
    """Real LSL both ways on loopback, real time: EMG from an outlet carrying 1e30 µV noise and
    a NaN burst drives the loop (shipped model), and a subscriber of the joint-target outlet
    receives only finite commands, one per tick; the run ends normally."""
    import threading
    import uuid

    from dexemg_cli.clock import SystemClock
    from dexemg_cli.session import Session as _Session

    sample = Path(__file__).resolve().parents[1] / "sample_data"
    _, emg = _Session(sample / "sample_session.mcap").emg()
    emg = emg[:2000].astype(np.float32).copy()  # 4 s
    emg[500:1000] = np.random.default_rng(0).uniform(-1e30, 1e30, (500, 8))  # 1 s of noise
    emg[1200:1300, ::2] = np.nan  # 0.2 s with half the channels NaN
    tag = uuid.uuid4().hex
    info = pylsl.StreamInfo("HostileEMG", "EMG", 8, 500, "float32", f"emg-{tag}")
    outlet = pylsl.StreamOutlet(info, chunk_size=10)
    out = LslOutput(NAMES, rate_hz=50.0, source_id=f"joints-{tag}")
    inlet = _resolve(out.source_id)
    opts = TeleopOptions(model=sample / "emg2pose-synthetic.pt", emg=f"lsl:source_id=emg-{tag}")
    loop = build_loop(opts, clock=SystemClock(), output=out)
    stop = threading.Event()

    def push() -> None:
        t0, n = time.monotonic(), 0
        while not stop.is_set() and n < len(emg):
            due = min(len(emg), int((time.monotonic() - t0) * 500))
            if due > n:
                outlet.push_chunk(emg[n:due])
                n = due
            time.sleep(0.004)

    pusher = threading.Thread(target=push)
    pusher.start()
    try:
        summary = loop.run(duration_s=4.5)
    finally:
        stop.set()
        pusher.join()
    received = []
    while True:
        chunk, _ = inlet.pull_chunk(timeout=0.5)
        if not chunk:
            break
        received.extend(chunk)
    out.close()
    received = np.array(received)
    assert len(received) >= summary.ticks - 5 and summary.ticks > 150
    assert np.all(np.isfinite(received))
    c = summary.counters
    assert c.emg_clipped > 0 and c.emg_nonfinite > 0 and c.nonfinite_blocked == 0


class _PoseRecorder(NoneOutput):
    """The none output, keeping every hand base pose it was sent."""

    def __init__(self) -> None:
        self.sent: list[tuple[int, np.ndarray]] = []

    def send(self, t_ns, joint_names, positions_rad, T_world_hand) -> None:
        super().send(t_ns, joint_names, positions_rad, T_world_hand)
        if T_world_hand is not None:
            self.sent.append((t_ns, np.array(T_world_hand)))


def test_log_records_the_calibrated_hand_base_pose_that_was_sent(tmp_path):
    """The log's /teleop/hand_pose is the pose the output received (tracker through the offset
    and the calibration), not the tracker input; the ROS 2 export's /tf follows it."""
    from dexemg_cli.export.ros2 import export_ros2
    from dexemg_cli.export.source import load_source
    from dexemg_cli.rotations import matrix_to_quat_xyzw

    session = write_session(tmp_path / "s.mcap", duration_s=1.0)
    ckpt = write_checkpoint(tmp_path / "m.pt")
    log = tmp_path / "log.mcap"
    cfg = load_config(safety__collision_check=False,
                      wrist__tracker_to_hand_xyz_m=[0.02, -0.01, 0.05])
    opts = TeleopOptions(model=ckpt, emg=f"replay:{session}", wrist=f"replay:{session}",
                         calibrate_wrist=True, log=log, config=cfg)
    out = _PoseRecorder()
    build_loop(opts, clock=SimulatedClock(), output=out).run()
    assert len(out.sent) > 10
    with Session(log) as s:
        hand = s.hand_poses()
        tracker = s.wrist_poses()
        recorded = s.metadata["teleop"]["hand_fingerprint"]
    from dexemg_cli.hands.fingerprint import hand_fingerprint
    from dexemg_cli.hands.robot import load_robot

    assert recorded == hand_fingerprint(load_robot("wave22", "right"))  # the driven hand
    assert hand.t_ns.tolist() == [t for t, _ in out.sent]
    sent_T = np.stack([T for _, T in out.sent])
    np.testing.assert_allclose(hand.position_m, sent_T[:, :3, 3], atol=1e-12)
    np.testing.assert_allclose(hand.orientation_xyzw, matrix_to_quat_xyzw(sent_T[:, :3, :3]),
                               atol=1e-12)
    # calibrated: the first pose sent is the configured home, far from the tracker's own pose
    np.testing.assert_allclose(hand.position_m[0], cfg.wrist.home_xyz_m, atol=1e-9)
    assert np.min(np.linalg.norm(tracker.position_m[:, None] - hand.position_m[None], axis=2)
                  ) > 1e-3
    src = load_source(log)
    assert src.base_pose is src.hand_base
    export_ros2(log, tmp_path / "bag.mcap")
    from rosbags.highlevel import AnyReader

    with AnyReader([tmp_path / "bag.mcap"]) as reader:
        conns = [c for c in reader.connections if c.topic == "/tf"]
        tfs = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(conns)]
    assert len(tfs) == len(out.sent)
    tr = np.array([[m.transforms[0].transform.translation.x,
                    m.transforms[0].transform.translation.y,
                    m.transforms[0].transform.translation.z] for m in tfs])
    np.testing.assert_array_equal(tr, hand.position_m)


def test_a_log_without_a_wrist_tracker_has_no_hand_pose(tmp_path):
    session = write_session(tmp_path / "s.mcap", duration_s=0.5)
    ckpt = write_checkpoint(tmp_path / "m.pt")
    log = tmp_path / "log.mcap"
    opts = TeleopOptions(model=ckpt, emg=f"replay:{session}", log=log,
                         config=load_config(safety__collision_check=False))
    build_loop(opts, clock=SimulatedClock(), output=NoneOutput()).run()
    with Session(log) as s:
        assert len(s.hand_poses().t_ns) == 0
        assert not s.has_topic("/teleop/hand_pose")
