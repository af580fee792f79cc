"""Decoded grip effort → closure beyond the decoded pose (`teleop.effort`), through the loop.

The mapping alone (contact rule, flexion directions, baseline, smoothing); the real loop driven
by an effort predictor of the test's own (an outside implementation of the `Predictor`
protocol) with the effort saturated at 1: every command stays inside the limits, out of
self-collision by the exact coal distance, within the velocity/acceleration bounds; the effort
is on its own log topic and on a real LSL stream; and a checkpoint without an effort output
gives bitwise the commands the loop gave before.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pylsl
import pytest

from dexemg_cli.clock import SimulatedClock
from dexemg_cli.errors import DexemgError
from dexemg_cli.hands import wave22
from dexemg_cli.hands.skeletons import FINGERS
from dexemg_cli.session import Session
from dexemg_cli.teleop.config import EffortConfig, load_config
from dexemg_cli.teleop.effort import (
    EffortMapper,
    contact_fingers,
    finger_closure,
    flexion_joints,
)
from dexemg_cli.teleop.outputs import LSL_EFFORT_STREAM_TYPE, LslOutput, NoneOutput
from dexemg_cli.teleop.projector import SafetyProjector
from dexemg_cli.teleop.runner import TeleopOptions, build_loop
from tests.teleop_support import write_checkpoint, write_session

NAMES = wave22.joint_names("right")
LOWER, UPPER = wave22.joint_limits("right")
INDEX = {n: i for i, n in enumerate(NAMES)}
V_MAX, A_MAX, DT = 6.0, 150.0, 0.02


def _closure(effort: float) -> float:
    """The closure the default mapping adds at a steady `effort`."""
    cfg = EffortConfig()
    return min(cfg.max_closure_rad, cfg.gain_rad * max(0.0, effort - cfg.baseline))


def pose(**angles: float) -> np.ndarray:
    """A wave22 pose (J,) in controller order: joints by unprefixed name, the rest 0."""
    q = np.zeros(len(NAMES))
    for name, value in angles.items():
        q[INDEX[f"right_{name}"]] = value
    return np.clip(q, LOWER, UPPER)


def closed_fingers(fingers, mcp=0.6, pip=0.7, dip=0.5) -> dict[str, float]:
    return {k: v for f in fingers for k, v in
            ((f"{f}_MCP_FE", mcp), (f"{f}_PIP", pip), (f"{f}_DIP", dip))}


OPEN = pose()
PINCH = pose(thumb_CMC_FE=0.5, thumb_MCP_FE=0.3, thumb_IP=0.3,
             **closed_fingers(("index", "middle")))
# A power grasp with every finger near its flexion limits: extra closure runs into the limits
# and into the palm (the self-collision projection's work).
FIST = pose(thumb_CMC_FE=1.5, thumb_MCP_FE=1.2, thumb_IP=1.5,
            **closed_fingers(("index", "middle", "ring", "pinky"), 1.5, 1.7, 1.35))


def mapper(**cfg) -> EffortMapper:
    return EffortMapper(EffortConfig(smoothing_s=0.0, **cfg), NAMES, LOWER, UPPER, DT)


def test_flexion_joints_are_every_finger_joint_but_ad_abduction_and_the_palm_arch():
    j = flexion_joints(NAMES, LOWER, UPPER)
    names = {NAMES[i] for i in j.index}
    assert names == {n for n in NAMES if not n.endswith(("_AA", "pinky_CMC"))}
    assert np.all(j.sign == 1.0)  # wave22 flexes toward the upper limits
    assert finger_closure(OPEN, j) == pytest.approx(np.zeros(5))
    assert finger_closure(UPPER, j) == pytest.approx(np.ones(5))


def test_contact_from_the_decoded_pose_only():
    j = flexion_joints(NAMES, LOWER, UPPER)
    assert not contact_fingers(OPEN, j, 0.2).any()
    assert contact_fingers(PINCH, j, 0.2).tolist() == [True, True, True, False, False]
    # the thumb alone closed is no grasp: it opposes a finger or nothing
    assert not contact_fingers(pose(thumb_CMC_FE=1.5, thumb_IP=1.5), j, 0.2).any()


def test_no_contact_no_extra_closure_even_at_full_effort():
    m = mapper()
    m.update(np.array([1.0]))
    assert np.array_equal(m.apply(OPEN), OPEN)
    assert m.contact_names() == []


def test_fingers_in_contact_close_along_flexion_by_gain_above_baseline():
    m = mapper(gain_rad=0.2, baseline=0.25, max_closure_rad=0.5)
    m.update(np.array([0.75, 0.75]))
    out = m.apply(PINCH)
    extra = 0.2 * (0.75 - 0.25)
    assert m.extra_rad == pytest.approx(extra)
    assert m.contact_names() == ["thumb", "index", "middle"]
    for i, name in enumerate(NAMES):
        digit = name.split("_")[1]
        closes = digit in ("thumb", "index", "middle") and not name.endswith("_AA")
        assert out[i] - PINCH[i] == pytest.approx(extra if closes else 0.0), name


def test_a_wrap_closes_only_each_digits_distal_joint():
    """More fingers in contact than a pinch has: a wrap (power grasp); only the fingertips'
    joints press (DIP, the thumb's IP), the proximal joints that would lever the object out
    stay; with `wrap_closes = "all"` every finger joint closes and the thumb's tip."""
    power = pose(thumb_CMC_FE=0.5, thumb_MCP_FE=0.3, thumb_IP=0.3,
                 **closed_fingers(("index", "middle", "ring")))
    m = mapper(gain_rad=0.2, baseline=0.0, max_closure_rad=0.5)
    m.update(np.array([1.0]))
    out = m.apply(power)
    assert m.contact_names() == ["thumb", "index", "middle", "ring"]
    for joint, closes in (("thumb_CMC_FE", False), ("thumb_MCP_FE", False), ("thumb_IP", True),
                          ("ring_MCP_FE", False), ("ring_PIP", False), ("ring_DIP", True),
                          ("index_DIP", True), ("pinky_DIP", False)):
        i = INDEX[f"right_{joint}"]
        assert out[i] - power[i] == pytest.approx(0.2 if closes else 0.0), joint
    every = mapper(gain_rad=0.2, baseline=0.0, max_closure_rad=0.5, wrap_closes="all")
    every.update(np.array([1.0]))
    out = every.apply(power)
    for joint, closes in (("thumb_CMC_FE", False), ("thumb_MCP_FE", False), ("thumb_IP", True),
                          ("ring_MCP_FE", True), ("ring_PIP", True), ("pinky_PIP", False)):
        i = INDEX[f"right_{joint}"]
        assert out[i] - power[i] == pytest.approx(0.2 if closes else 0.0), joint
    # a tripod counted as a pinch
    m3 = mapper(gain_rad=0.2, baseline=0.0, pinch_fingers=3, max_closure_rad=0.5)
    m3.update(np.array([1.0]))
    i = INDEX["right_thumb_CMC_FE"]
    assert m3.apply(power)[i] - power[i] == pytest.approx(0.2)


def test_the_closure_stops_at_the_servos_full_effort():
    m = mapper()  # the defaults
    for e, want in ((0.0, 0.0), (0.05, 0.03), (0.1, 0.08), (0.5, 0.15), (1.0, 0.15)):
        m.update(np.array([e]))
        m.apply(PINCH)
        assert m.extra_rad == pytest.approx(want), e


def test_effort_at_or_below_baseline_adds_nothing():
    m = mapper(baseline=0.3)
    for e in (0.0, 0.1, 0.3):
        m.update(np.array([e]))
        assert np.array_equal(m.apply(PINCH), PINCH)
        assert m.extra_rad == 0.0


def test_smoothing_nonfinite_values_and_reset():
    m = EffortMapper(EffortConfig(smoothing_s=0.1), NAMES, LOWER, UPPER, DT)
    m.update(np.array([0.0]))
    m.update(np.array([1.0]))
    assert m.smoothed == pytest.approx(1 - np.exp(-DT / 0.1))
    m.update(np.array([np.nan, 5.0]))  # NaN ignored and counted, 5 clipped to 1
    assert m.rejected == 1 and m.effort == 1.0
    m.reset()
    assert m.smoothed == 0.0 and m.effort == 0.0


def test_effort_config_is_validated():
    assert load_config().effort == EffortConfig()
    with pytest.raises(DexemgError, match="gain_rad"):
        load_config(effort__gain_rad=5.0)
    with pytest.raises(DexemgError, match="baseline"):
        load_config(effort__baseline=1.0)
    with pytest.raises(DexemgError, match="wrap_closes"):
        load_config(effort__wrap_closes="tips")
    assert load_config(effort__wrap_closes="all").effort.wrap_closes == "all"


class EffortPredictor:
    """An outside implementation of teleop's `Predictor`: one frame per 10 EMG samples
    (500 Hz → 50 Hz), closing from the open hand to `grasp` over 0.4 s with the effort
    ramping to `effort` at the same time; then held."""

    def __init__(self, grasp: np.ndarray, effort: float = 1.0) -> None:
        self.grasp, self.peak = grasp, effort
        self.samples = 0
        self.effort: np.ndarray | None = None

    def push(self, emg_uV: np.ndarray) -> np.ndarray:
        first = self.samples // 10
        self.samples += len(emg_uV)
        k = np.arange(first, self.samples // 10)
        s = np.clip(k * 0.02 / 0.4, 0.0, 1.0)[:, None]
        self.effort = self.peak * s[:, 0]
        return (1 - s) * OPEN + s * self.grasp

    def reset(self, theta0_rad: np.ndarray | None = None) -> None:
        self.samples = 0


class Recorder:
    """A robot output that keeps the commands and the efforts it was sent."""

    def __init__(self) -> None:
        self.q: list[np.ndarray] = []
        self.efforts: list[tuple[int, float, float]] = []

    def send(self, t_ns, joint_names, positions_rad, T_world_hand):
        self.q.append(np.array(positions_rad))

    def send_effort(self, t_ns, effort, closure_rad):
        self.efforts.append((t_ns, effort, closure_rad))

    def close(self):
        pass


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("effort")
    return {"session": write_session(d / "s.mcap", duration_s=2.0),
            "ckpt": write_checkpoint(d / "m.pt"), "dir": d}


@pytest.fixture(scope="module")
def projector():
    return SafetyProjector("wave22", "right")


def run_loop(files, predictor=None, output=None, log: Path | None = None, ticks=None,
             duration_s=1.6, **config):
    cfg = load_config(safety__max_velocity_rad_s=V_MAX, safety__max_acceleration_rad_s2=A_MAX,
                      **config)
    opts = TeleopOptions(model=files["ckpt"], emg=f"replay:{files['session']}", log=log,
                         config=cfg)
    output = output if output is not None else Recorder()
    loop = build_loop(opts, clock=SimulatedClock(), output=output)
    if predictor is not None:
        loop.predictor = predictor
    summary = loop.run(duration_s=duration_s, max_ticks=ticks)
    return loop, summary, output


def check_safe(q: np.ndarray, projected: np.ndarray, projector) -> None:
    """Limits, exact collision-freedom, and the bounds the safety layer documents."""
    assert np.all(np.isfinite(q))
    assert np.all(q >= LOWER - 1e-12) and np.all(q <= UPPER + 1e-12)
    assert min(projector.distance_m(x) for x in q) >= 0.0
    v = np.diff(q, axis=0) / DT
    dv = np.abs(np.diff(v, axis=0))
    touched = projected[1:] | projected[:-1]
    assert np.abs(v[~projected[1:]]).max(initial=0) <= V_MAX + 1e-9
    assert np.abs(v).max(initial=0) <= 2 * V_MAX + 1e-9
    assert dv[~touched[1:]].max(initial=0) <= A_MAX * DT + 1e-9


@pytest.mark.parametrize("grasp", [PINCH, FIST], ids=["pinch", "fist"])
def test_saturated_effort_stays_inside_the_safety_bounds(files, projector, tmp_path, grasp):
    log = tmp_path / "log.mcap"
    loop, summary, out = run_loop(files, EffortPredictor(grasp), log=log)
    s = Session(log)
    q = s.joint_positions("/teleop/command").positions_rad
    stats = [p for _, p in s.json_messages("/teleop/stats")]
    check_safe(q, np.array([p["collision_projected"] for p in stats]), projector)
    assert summary.effort is not None and summary.effort["max"] == 1.0
    assert summary.effort["closing_ticks"] > 0
    assert summary.effort["closure_max_rad"] == pytest.approx(_closure(1.0))
    # the loop did close beyond the decoded pose where the limits and the palm allow it (in
    # the fist, a wrap, only the fingertip's joint closes: 0.05 rad short of its limit)
    _, _, plain = run_loop(files, EffortPredictor(grasp), effort__enabled=False)
    flex = [INDEX[f"right_index_{j}"] for j in ("MCP_FE", "PIP", "DIP")]
    gained = q[-1, flex] - plain.q[-1][flex]
    assert np.all(gained >= -1e-9) and gained.max() > 0.04
    # the output got every tick's effort, the log one record per tick with new frames
    assert len(out.efforts) == summary.ticks - 1  # none before the first frame
    assert out.efforts[-1][1] == 1.0


def test_effort_topic_in_the_log_is_typed_and_readable(files, tmp_path):
    log = tmp_path / "log.mcap"
    _, summary, _ = run_loop(files, EffortPredictor(PINCH, effort=0.6), log=log)
    s = Session(log)
    records = s.json_messages("/model/effort")
    assert len(records) == summary.effort["ticks"] > 0
    t_ns, last = records[-1]
    assert last["effort"] == pytest.approx(0.6)
    assert last["fingers"] == ["thumb", "index", "middle"]
    assert last["closure_rad"] == pytest.approx(_closure(0.6), abs=1e-3)
    assert all(0.0 <= r["effort"] <= 1.0 for _, r in records)
    from dexemg_cli.session.schemas import JSON_SCHEMAS

    schema = JSON_SCHEMAS["/model/effort"][1]
    assert set(last) <= set(schema["properties"]) and set(schema["required"]) <= set(last)


def test_effort_reaches_a_real_lsl_inlet(files):
    out = LslOutput(NAMES, rate_hz=50.0, source_id=f"dexemg-effort-{time.time_ns()}")
    cfg = load_config(safety__collision_check=False, effort__smoothing_s=0.0)
    opts = TeleopOptions(model=files["ckpt"], emg=f"replay:{files['session']}", config=cfg)
    loop = build_loop(opts, clock=SimulatedClock(), output=out)
    loop.predictor = EffortPredictor(PINCH, effort=1.0)
    found = pylsl.resolve_byprop("source_id", out.source_id + "-effort", 1, 5.0)
    assert found, "the effort outlet was not found on the local network"
    info = found[0]
    assert info.type() == LSL_EFFORT_STREAM_TYPE and info.channel_count() == 2
    inlet = pylsl.StreamInlet(info)
    inlet.open_stream(timeout=5.0)
    ch = inlet.info(timeout=5.0).desc().child("channels").child("channel")
    labels = []
    while not ch.empty():
        labels.append(ch.child_value("label"))
        ch = ch.next_sibling()
    assert labels == ["effort", "closure_rad"]
    time.sleep(0.2)
    loop.emg_source.start()
    for _ in range(40):
        loop.tick(loop.clock.now_ns())
        loop.clock.sleep_until_ns(loop.clock.now_ns() + loop.period_ns)
    samples, _ = inlet.pull_chunk(timeout=2.0)
    deadline = time.monotonic() + 3.0
    while len(samples) < 20 and time.monotonic() < deadline:
        more, _ = inlet.pull_chunk(timeout=0.5)
        samples += more
    out.close()
    assert len(samples) >= 20
    effort = np.array(samples)
    assert np.all((effort[:, 0] >= 0) & (effort[:, 0] <= 1))
    assert effort[-1, 0] == pytest.approx(1.0)
    assert effort[-1, 1] == pytest.approx(_closure(1.0), abs=1e-6)


@pytest.mark.parametrize("mode", ["stream", "window"])
def test_a_checkpoint_without_effort_changes_nothing(files, tmp_path, mode):
    """Today's checkpoints have no effort output: the mapping's default (on) and off give
    bitwise the same commands, no effort topic, no effort stream, no effort summary."""
    log = tmp_path / f"log-{mode}.mcap"
    _, on, a = run_loop(files, log=log, duration_s=1.0, loop__mode=mode)
    _, off, b = run_loop(files, duration_s=1.0, loop__mode=mode, effort__enabled=False)
    assert np.array_equal(np.array(a.q), np.array(b.q))
    assert on.effort is None and a.efforts == [] and "effort" not in on.as_dict()
    assert "/model/effort" not in Session(log).topics


def test_the_sim_output_records_the_effort():
    from dexemg_cli.sim.robot import SimRobot

    robot = SimRobot(scene="empty", realtime=False)
    loop_names = tuple(robot.scene.joint_names)
    robot.send(0, loop_names, np.zeros(len(loop_names)), None)
    robot.send_effort(0, 0.7, 0.05)
    assert robot.last_effort == (0, 0.7, 0.05) and robot.effort_count == 1
    robot.close()


def test_the_none_output_needs_no_effort_method(files):
    """Outputs without `send_effort` (none, any outside one) still run with an effort model."""
    _, summary, _ = run_loop(files, EffortPredictor(PINCH), output=NoneOutput(), ticks=30)
    assert summary.effort is not None and summary.ticks == 30
    assert len(FINGERS) == 5


def test_the_run_summary_prints_effort_stats_only_when_present(files):
    from rich.console import Console

    from dexemg_cli.commands.teleop import _summary_table

    def rendered(summary) -> str:
        console = Console(record=True, width=140)
        console.print(_summary_table(summary))
        return console.export_text()

    _, with_effort, _ = run_loop(files, EffortPredictor(PINCH), ticks=40)
    text = rendered(with_effort)
    assert "grip effort mean / max" in text and "effort closure" in text
    _, plain, _ = run_loop(files, ticks=20)
    assert "grip effort" not in rendered(plain)


def test_finger_closure_bitwise_equals_the_per_tick_count_formula():
    """The per-digit joint count is computed once per hand (`FlexionJoints.count`); closure
    on a replay of random poses is bitwise what counting on every call gave."""
    j = flexion_joints(NAMES, LOWER, UPPER)
    rng = np.random.default_rng(7)
    for q in rng.uniform(LOWER, UPPER, size=(200, len(NAMES))):
        frac = np.clip((q[j.index] - j.straight_rad) * j.sign / j.travel_rad, 0.0, 1.0)
        total = np.bincount(j.digit, frac, minlength=len(FINGERS))
        count = np.bincount(j.digit, minlength=len(FINGERS)).astype(np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            expected = total / count
        np.testing.assert_array_equal(finger_closure(q, j), expected)
        assert finger_closure(q, j).tobytes() == expected.tobytes()


def test_the_viewed_output_passes_the_effort_on_only_to_an_output_that_takes_it():
    pytest.importorskip("viser")
    from dexemg_cli.teleop.view import ViewedOutput

    inner = Recorder()
    viewed = ViewedOutput(inner, NAMES, 50.0, port=0)
    try:
        viewed.send_effort(5, 0.4, 0.01)
        assert inner.efforts == [(5, 0.4, 0.01)]
    finally:
        viewed.close()
    plain = ViewedOutput(NoneOutput(), NAMES, 50.0, port=0)
    try:
        plain.send_effort(5, 0.4, 0.01)  # NoneOutput has no send_effort: nothing to call
    finally:
        plain.close()


def test_mapper_apply_bitwise_equals_the_reference_rule_on_a_replay():
    """`EffortMapper.apply` (per-hand masks computed once) on a replay of random poses and
    efforts gives bitwise the closure of the module's rule written out directly."""
    for wrap in ("distal", "all"):
        m = mapper(wrap_closes=wrap)
        j = m.joints
        last = np.array([i == j.index[j.digit == d].max() for i, d in zip(j.index, j.digit,
                                                                          strict=True)])
        wrap_mask = last if wrap == "distal" else ~((j.digit == 0) & ~last)
        rng = np.random.default_rng(3)
        for q, e in zip(rng.uniform(LOWER, UPPER, size=(300, len(NAMES))),
                        rng.uniform(0, 1, 300), strict=True):
            m.update(np.array([e]))
            out = m.apply(q).copy()
            cfg = m.cfg
            extra = min(cfg.max_closure_rad, cfg.gain_rad * max(0.0, m.smoothed - cfg.baseline))
            contact = contact_fingers(q, j, cfg.contact_closure)
            expected = q.copy()
            if extra > 0.0 and contact.any():
                mask = contact[j.digit]
                if int(contact[1:].sum()) > cfg.pinch_fingers:
                    mask = mask & wrap_mask
                expected[j.index[mask]] += extra * j.sign[mask]
            assert out.tobytes() == expected.tobytes()


def test_a_hand_without_flexion_joints_adds_and_reports_no_closure():
    """Only ad/abduction joints (symmetric ranges): the mapper is unusable, the command passes
    unchanged and no closure is reported for it."""
    names = ("right_index_MCP_AA", "right_middle_MCP_AA")
    m = EffortMapper(EffortConfig(smoothing_s=0.0), names, np.array([-0.3, -0.3]),
                     np.array([0.3, 0.3]), DT)
    assert not m.usable
    m.update(np.array([1.0]))
    q = np.array([0.1, -0.1])
    assert np.array_equal(m.apply(q), q) and m.extra_rad == 0.0 and not m.contact.any()


def test_the_sim_output_keeps_only_the_newest_effort(files):
    """`teleop --sim` may run for hours: the simulator output keeps the newest effort and a
    count, not a list per tick (the log has every record)."""
    from dexemg_cli.sim.robot import SimRobot

    out = SimRobot(scene="empty", realtime=True)
    try:
        _, summary, _ = run_loop(files, EffortPredictor(PINCH, effort=0.6), output=out,
                                 duration_s=0.6)
    finally:
        out.close()
    assert out.effort_count == summary.ticks - 1  # every tick after the first frame
    assert out.last_effort is not None and out.last_effort[1] == pytest.approx(0.6)
    assert not any(isinstance(v, list) for v in vars(out).values())
