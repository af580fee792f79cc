"""The control loop on simulated time: replay → model → safety → output, deterministically."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dexemg_cli.clock import SimulatedClock
from dexemg_cli.errors import DexemgError
from dexemg_cli.hands import wave22
from dexemg_cli.model import load_checkpoint, predict_session
from dexemg_cli.session import Session
from dexemg_cli.teleop.config import load_config
from dexemg_cli.teleop.loop import ExpSmoother
from dexemg_cli.teleop.runner import TeleopOptions, build_loop, run_teleop
from dexemg_cli.teleop.safety import WatchdogState
from tests.teleop_support import write_checkpoint, write_session

LOWER, UPPER = wave22.joint_limits("right")


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("teleop")
    return {
        "session": write_session(d / "s.mcap", duration_s=4.0),
        "ckpt": write_checkpoint(d / "m.pt"),
        "dir": d,
    }


class _Recorder:
    """A RobotOutput that keeps what it was sent."""

    def __init__(self) -> None:
        self.t_ns: list[int] = []
        self.q: list[np.ndarray] = []
        self.poses: list[np.ndarray | None] = []
        self.closed = False

    def send(self, t_ns, joint_names, positions_rad, T_world_hand):
        assert tuple(joint_names) == wave22.joint_names("right")
        self.t_ns.append(t_ns)
        self.q.append(np.array(positions_rad))
        self.poses.append(None if T_world_hand is None else np.array(T_world_hand))

    def close(self):
        self.closed = True


class _Stalling:
    """Wraps a source and loses every chunk while the clock is inside [start, end)."""

    def __init__(self, inner, clock, start_ns, end_ns) -> None:
        self.inner, self.clock = inner, clock
        self.start_ns, self.end_ns = start_ns, end_ns
        self.kind, self.name = inner.kind, "stalling"

    def start(self):
        self.inner.start()
        self.start_ns += self.clock.now_ns()
        self.end_ns += self.clock.now_ns()

    def read(self, timeout_s):
        chunks = self.inner.read(timeout_s)
        return [] if self.start_ns <= self.clock.now_ns() < self.end_ns else chunks

    def stop(self):
        self.inner.stop()

    @property
    def exhausted(self):
        return self.inner.exhausted


def _opts(files, **kw):
    kw.setdefault("config", load_config(safety__collision_check=False))
    return TeleopOptions(model=files["ckpt"], emg=f"replay:{files['session']}", **kw)


def test_replay_commands_stay_within_limits_and_motion_bounds(files):
    cfg = load_config(safety__collision_check=False, safety__max_velocity_rad_s=3.0,
                      safety__max_acceleration_rad_s2=100.0)
    out = _Recorder()
    loop = build_loop(_opts(files, config=cfg), clock=SimulatedClock(), output=out)
    summary = loop.run()
    q = np.array(out.q)
    assert summary.ticks == len(q) and 195 <= len(q) <= 202  # 4 s at 50 Hz
    assert summary.missed_ticks == 0
    assert summary.frames == 200  # one pose frame per 10 samples
    assert np.all(q >= LOWER - 1e-12) and np.all(q <= UPPER + 1e-12)
    v = np.diff(q, axis=0) / 0.02
    assert np.abs(v).max() <= 3.0 + 1e-9
    assert np.abs(np.diff(v, axis=0)).max() <= 100.0 * 0.02 + 1e-9
    assert np.all(np.diff(out.t_ns) == 20_000_000)
    assert summary.states.get("ok", 0) >= 190


def test_streaming_commands_equal_offline_stream_predictions(files):
    log = files["dir"] / "stream_log.mcap"
    # Bounds so loose that the safety layer passes the model's output through unchanged.
    cfg = load_config(safety__collision_check=False, safety__max_velocity_rad_s=1e6,
                      safety__max_acceleration_rad_s2=1e9)
    summary = run_teleop(_opts(files, config=cfg, log=log), clock=SimulatedClock())
    ckpt = load_checkpoint(files["ckpt"])
    _, emg = Session(files["session"]).emg()
    _, offline = predict_session(ckpt, emg, 500.0, mode="stream")
    s = Session(log)
    pred = s.joint_positions("/model/prediction")
    assert list(pred.names) == list(wave22.joint_names("right"))
    names = list(ckpt.joint_names)
    order = [names.index(n) for n in pred.names]
    frames = [p["frames_total"] for _, p in s.json_messages("/teleop/stats")
              if p["samples"] > 0]
    assert len(frames) == len(pred.positions_rad) == summary.frames
    expected = offline[np.array(frames) - 1][:, order]
    np.testing.assert_allclose(pred.positions_rad, expected, atol=1e-5)
    cmd = s.joint_positions("/teleop/command")
    in_range = np.all((expected >= LOWER) & (expected <= UPPER), axis=1)
    # Where the model stayed inside the limits, the command is the model's pose.
    cmd_at_pred = cmd.positions_rad[np.isin(cmd.t_ns, pred.t_ns)]
    np.testing.assert_allclose(cmd_at_pred[in_range], expected[in_range], atol=1e-5)
    # And everything was logged: the input EMG is the session's EMG.
    _, logged_emg = s.emg()
    np.testing.assert_array_equal(logged_emg, emg[:len(logged_emg)])
    assert len(logged_emg) >= len(emg) - 10


def test_stall_holds_after_100ms_then_relaxes_to_rest_and_resumes(files):
    clock = SimulatedClock()
    cfg = load_config(safety__collision_check=False)
    out = _Recorder()
    loop = build_loop(_opts(files, config=cfg), clock=clock, output=out)
    stall_start_ns, stall_end_ns = 1_000_000_000, 2_600_000_000
    loop.emg_source = _Stalling(loop.emg_source, clock, stall_start_ns, stall_end_ns)
    states: list[WatchdogState] = []
    t_rel: list[int] = []
    start = clock.now_ns()
    real_tick = loop.tick

    def tick(now_ns):
        state = real_tick(now_ns)
        states.append(state)
        t_rel.append(now_ns - start)
        return state

    loop.tick = tick
    loop.run()
    t_rel_a, q = np.array(t_rel), np.array(out.q)
    names = [s.value for s in states]
    # The last chunk before the stall is read at t = 0.98 s (due at 0.978 s).
    last_data = 980_000_000
    first_hold = t_rel_a[names.index("hold")]
    first_rest = t_rel_a[names.index("rest")]
    assert first_hold == last_data + 100_000_000
    assert first_rest == last_data + 1_000_000_000
    assert all(s == "ok" for s, t in zip(names, t_rel_a, strict=True)
               if 20_000_000 <= t < first_hold)
    # Hold: after decelerating within the acceleration bound, the pose stays put.
    hold = (t_rel_a >= first_hold + 60_000_000) & (t_rel_a < first_rest)
    assert hold.sum() > 30
    assert np.ptp(q[hold], axis=0).max() < 1e-12
    # Rest: slow motion toward the rest pose, within the rest speed.
    rest = loop.safety.rest_rad
    in_rest = (t_rel_a >= first_rest) & (t_rel_a < stall_end_ns)
    v = np.abs(np.diff(q[in_rest], axis=0)) / 0.02
    assert v.max() <= cfg.watchdog.rest_velocity_rad_s + 1e-9
    err = np.abs(q[in_rest] - rest).max(axis=1)
    assert np.all(np.diff(err) <= 1e-12) and err[-1] < err[0]
    # Resume: back to ok, moving smoothly (bounded acceleration) from where it was.
    resumed = t_rel_a >= stall_end_ns
    assert names[int(np.argmax(resumed))] == "ok"
    dq = np.diff(q, axis=0) / 0.02
    assert np.abs(np.diff(dq, axis=0)).max() <= cfg.safety.max_acceleration_rad_s2 * 0.02 + 1e-9


def test_window_mode_and_smoothing_run_within_limits(files):
    cfg = load_config(safety__collision_check=False, loop__mode="window", loop__smoothing=0.5)
    out = _Recorder()
    summary = build_loop(_opts(files, config=cfg, duration_s=1.0), clock=SimulatedClock(),
                         output=out).run(duration_s=1.0)
    q = np.array(out.q)
    assert summary.frames == 49 and len(q) == 50
    assert np.all(q >= LOWER - 1e-12) and np.all(q <= UPPER + 1e-12)


def test_exp_smoother_uses_normalised_exponential_weights():
    sm = ExpSmoother(m=0.7, joints=2)
    frames = [np.array([1.0, 0.0]), np.array([3.0, 1.0]), np.array([-2.0, 4.0])]
    for f in frames:
        value = sm.update(f)
    w = np.exp(-0.7 * np.arange(3))[::-1]  # oldest frame has the smallest weight
    np.testing.assert_allclose(value, (w[:, None] * np.array(frames)).sum(0) / w.sum())


def test_wrist_source_sets_the_hand_base_pose_after_calibration(files):
    out = _Recorder()
    opts = _opts(files, wrist=f"replay:{files['session']}", calibrate_wrist=True)
    build_loop(opts, clock=SimulatedClock(), output=out).run(duration_s=2.0)
    poses = [p for p in out.poses if p is not None]
    assert len(poses) > 90
    home = np.eye(4)
    home[:3, 3] = (0.0, 0.0, 0.3)
    np.testing.assert_allclose(poses[0], home, atol=1e-9)  # calibrated on the first pose
    assert np.linalg.norm(poses[-1][:3, 3] - poses[0][:3, 3]) > 0.005  # and it follows


def test_slow_output_counts_missed_ticks(files):
    clock = SimulatedClock()

    class Slow(_Recorder):
        def send(self, t_ns, joint_names, positions_rad, T_world_hand):
            super().send(t_ns, joint_names, positions_rad, T_world_hand)
            clock.advance_ns(50_000_000)  # a 50 ms stall in the robot driver

    summary = build_loop(_opts(files), clock=clock, output=Slow()).run(duration_s=1.0)
    assert summary.missed_ticks >= 15
    assert summary.ticks + summary.missed_ticks >= 45


def test_bad_sources_and_models_give_clear_errors(files, tmp_path):
    with pytest.raises(DexemgError, match="unknown source"):
        build_loop(TeleopOptions(model=files["ckpt"], emg="nonsense:1"), output=_Recorder())
    with pytest.raises(DexemgError, match="does not exist"):
        build_loop(TeleopOptions(model=files["ckpt"], emg=f"replay:{tmp_path / 'x.mcap'}"),
                   output=_Recorder())
    with pytest.raises(DexemgError, match="checkpoint"):
        build_loop(TeleopOptions(model=tmp_path / "none.pt", emg=f"replay:{files['session']}"),
                   output=_Recorder())
    four = write_session(tmp_path / "four.mcap", duration_s=0.5, channels=4, wrist=False)
    loop = build_loop(TeleopOptions(model=files["ckpt"], emg=f"replay:{four}",
                                    config=load_config(safety__collision_check=False)),
                      clock=SimulatedClock(), output=_Recorder())
    with pytest.raises(DexemgError, match="4 channels but the model expects 8"):
        loop.run()
    fast = write_session(tmp_path / "fast.mcap", duration_s=0.5, rate_hz=1000.0, wrist=False)
    loop = build_loop(TeleopOptions(model=files["ckpt"], emg=f"replay:{fast}",
                                    config=load_config(safety__collision_check=False)),
                      clock=SimulatedClock(), output=_Recorder())
    with pytest.raises(DexemgError, match="1000 Hz"):
        loop.run()


def test_live_synthetic_operator_drives_the_loop(files):
    out = _Recorder()
    opts = TeleopOptions(model=files["ckpt"], emg="synthetic:user=1,seed=3",
                         wrist="synthetic:user=1,seed=3", calibrate_wrist=True,
                         config=load_config(safety__collision_check=False))
    summary = build_loop(opts, clock=SimulatedClock(), output=out).run(duration_s=1.0)
    assert summary.ticks == 50 and summary.frames >= 45
    assert summary.states.get("ok", 0) >= 45
    assert sum(p is not None for p in out.poses) >= 45
    q = np.array(out.q)
    assert np.all(q >= LOWER - 1e-12) and np.all(q <= UPPER + 1e-12)


@pytest.fixture(scope="module")
def projector():
    from dexemg_cli.teleop.projector import SafetyProjector

    return SafetyProjector(robot="wave22", side="right")


def test_replay_through_the_loop_is_never_in_collision(files, projector):
    out = _Recorder()
    cfg = load_config(safety__max_velocity_rad_s=20.0, safety__max_acceleration_rad_s2=2000.0)
    loop = build_loop(_opts(files, config=cfg), clock=SimulatedClock(), output=out)
    summary = loop.run(duration_s=2.0)
    assert summary.ticks == 100
    q = np.array(out.q)
    assert np.all(q >= LOWER - 1e-12) and np.all(q <= UPPER + 1e-12)
    assert min(projector.distance_m(x) for x in q) >= 0.0


class _Adversary:
    """A predictor that asks for a random pose within the limits every frame (≈60 % of such
    poses put fingers through each other)."""

    effort = None  # no grip-effort output

    def __init__(self, names, seed=0):
        self.rng = np.random.default_rng(seed)
        self.names = names

    def push(self, emg_uV):
        return self.rng.uniform(LOWER, UPPER, (len(emg_uV) // 10, len(LOWER)))

    def reset(self, theta0_rad=None):
        return None


def test_colliding_targets_are_projected_out_of_collision(files, projector):
    out = _Recorder()
    cfg = load_config(safety__max_velocity_rad_s=1e3, safety__max_acceleration_rad_s2=1e6)
    loop = build_loop(_opts(files, config=cfg), clock=SimulatedClock(), output=out)
    loop.predictor = _Adversary(wave22.joint_names("right"))
    summary = loop.run(duration_s=2.0)
    q = np.array(out.q)
    assert summary.counters.collisions_rejected > 20
    assert min(projector.distance_m(x) for x in q) >= 0.0
    assert np.all(q >= LOWER - 1e-12) and np.all(q <= UPPER + 1e-12)


SAMPLE = Path(__file__).resolve().parents[1] / "sample_data"


def test_sample_session_with_the_shipped_model_is_safe_and_matches_offline_stream(
        tmp_path, projector):
    """The embedded default: the shipped checkpoint driving the shipped session."""
    ckpt_path, session = SAMPLE / "emg2pose-synthetic.pt", SAMPLE / "sample_session.mcap"
    out = _Recorder()
    log = tmp_path / "sample.mcap"
    opts = TeleopOptions(model=ckpt_path, emg=f"replay:{session}", wrist=f"replay:{session}",
                         calibrate_wrist=True, log=log)
    loop = build_loop(opts, clock=SimulatedClock(), output=out)
    summary = loop.run(duration_s=6.0)
    assert summary.ticks == 300 and summary.missed_ticks == 0
    q = np.array(out.q)
    assert np.all(q >= LOWER - 1e-12) and np.all(q <= UPPER + 1e-12)
    assert min(projector.distance_m(x) for x in q) >= 0.0
    v = np.abs(np.diff(q, axis=0)) / 0.02
    moved = ~np.array([p["collision_projected"] for _, p in Session(log).json_messages(
        "/teleop/stats")])[1:]
    assert v[moved].max() <= 6.0 + 1e-9  # velocity bound wherever no projection intervened
    # The model's own output equals offline streaming inference on the same samples.
    ckpt = load_checkpoint(ckpt_path)
    _, emg = Session(session).emg()
    _, offline = predict_session(ckpt, emg[:3000], 500.0, mode="stream")
    s = Session(log)
    pred = s.joint_positions("/model/prediction")
    names = list(ckpt.joint_names)
    order = [names.index(n) for n in pred.names]
    frames = [p["frames_total"] for _, p in s.json_messages("/teleop/stats") if p["samples"]]
    np.testing.assert_allclose(pred.positions_rad, offline[np.array(frames) - 1][:, order],
                               atol=1e-5)


def test_a_slow_rate_does_not_sleep_past_the_duration(files):
    clock = SimulatedClock()
    cfg = load_config(safety__collision_check=False, loop__rate_hz=1.0)  # one tick per second
    loop = build_loop(_opts(files, config=cfg), clock=clock, output=_Recorder())
    start = clock.now_ns()
    summary = loop.run(duration_s=0.5)
    assert summary.ticks == 1
    assert clock.now_ns() - start == 500_000_000


def test_emg_slower_than_declared_and_a_flat_channel_are_warned_and_logged(files, caplog):
    """A session whose samples come at 250 Hz under 500 Hz metadata (a device left at the
    wrong setting), with channel 5 dead: the loop warns once each, in every mode (no panel),
    and the teleop log and summary carry the findings."""
    from dexemg_cli.session import SessionWriter
    from tests.teleop_support import T0_NS, emg_signal

    slow = files["dir"] / "slow.mcap"
    x = emg_signal(3.0)
    x[:, 4] = 0.01 * np.sin(np.arange(len(x)))  # below the flat threshold
    with SessionWriter(slow, {"session_id": "slow", "emg_sample_rate_hz": 500.0,
                              "emg_channel_count": 8}) as w:
        for k, i in enumerate(range(0, len(x) // 2, 5)):  # 5 samples every 20 ms: 250 Hz
            w.write_emg(T0_NS + k * 20_000_000, x[i:i + 5], 500.0)
    log = files["dir"] / "slow_log.mcap"
    opts = TeleopOptions(model=files["ckpt"], emg=f"replay:{slow}", log=log,
                         config=load_config(safety__collision_check=False))
    with caplog.at_level("WARNING"):
        summary = run_teleop(opts, clock=SimulatedClock())
    lines = [r.getMessage() for r in caplog.records]
    assert sum("by its timestamps but declares 500 Hz" in m for m in lines) == 1, lines
    assert sum("EMG flat: ch5" in m for m in lines) == 1, lines
    assert summary.signal is not None and not summary.signal.rate_ok
    assert summary.signal.measured_rate_hz == pytest.approx(250.0, rel=0.03)
    assert summary.as_dict()["emg_signal"]["flat_channels"] == [5]
    events = [p["message"] for _, p in Session(log).json_messages("/teleop/events")]
    assert any("declares 500 Hz" in e for e in events) and any("ch5" in e for e in events)
    (_, last), = [m for m in Session(log).json_messages("/teleop/events")
                  if m[1]["event"] == "signal_summary"]
    signal = last["signal"]
    assert signal["stuck_channels"] == [] and signal["flat_channels"] == [5]
    assert not signal["rate_ok"] and signal["measured_rate_hz"] == pytest.approx(250, rel=0.03)
