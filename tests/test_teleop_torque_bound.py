"""The effort's grip-torque bound (`teleop.effort`, `EffortMapper.bound`): the decoded effort
sets the share of the servo torque a grip may use, through the lead of each flexion command
over the robot's measured angle.

The rule alone; the loop refusing it on an output without measured joints and running it on
the simulator's; and in physics, the over-closed grip that crushes an egg held to a relaxed
effort's share places it, while a full effort's share leaves a heavy grip as it was.
"""

from __future__ import annotations

import numpy as np
import pytest

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands import wave22
from dexemg_cli.teleop.config import EffortConfig, load_config
from dexemg_cli.teleop.effort import EffortMapper
from dexemg_cli.teleop.robot_output import joint_state_reader
from tests.test_teleop_effort import FIST, INDEX, LOWER, NAMES, UPPER, EffortPredictor, run_loop

FULL_LEAD_RAD = EffortConfig().full_torque_lead_rad


def bounded(effort: float, **cfg) -> EffortMapper:
    m = EffortMapper(EffortConfig(smoothing_s=0.0, torque_bound=True, **cfg), NAMES, LOWER,
                     UPPER, 0.02)
    m.update(np.array([effort]))
    return m


def j(name: str) -> int:
    return INDEX[f"right_{name}"]


def test_the_bound_holds_a_blocked_flexion_joint_to_the_efforts_share_of_the_lead():
    measured = np.clip(np.full(len(NAMES), 0.4), LOWER, UPPER)
    target = measured.copy()
    target[j("index_PIP")] += 0.3  # a decoded pose closed far past where the finger stopped
    target[j("middle_PIP")] += 0.01  # a lead within any bound
    target[j("ring_PIP")] -= 0.3  # opening: never bounded
    target[j("index_MCP_AA")] += 0.3  # ad/abduction: not a flexion joint
    for effort, share in ((0.0, 0.2), (0.1, 0.2), (0.5, 0.5), (1.0, 1.0)):
        out = bounded(effort).bound(target, measured)
        assert out[j("index_PIP")] == pytest.approx(0.4 + share * FULL_LEAD_RAD)
        for name in ("middle_PIP", "ring_PIP", "index_MCP_AA"):
            assert out[j(name)] == target[j(name)]
    m = bounded(0.3, torque_floor=0.0, full_torque_effort=0.6)
    out = m.bound(target, measured)
    assert out[j("index_PIP")] == pytest.approx(0.4 + 0.5 * FULL_LEAD_RAD)
    assert m.bounded_rad == pytest.approx(0.3 - 0.5 * FULL_LEAD_RAD)


def test_a_joint_read_as_not_finite_is_not_bounded_and_the_command_stays_finite():
    measured = np.clip(np.full(len(NAMES), 0.4), LOWER, UPPER)
    target = measured + 0.3 * (UPPER > 0.5)
    m = bounded(0.0)
    m.bound(target, measured)  # a reading before, so the closing speed is used too
    broken = measured.copy()
    broken[j("index_PIP")] = np.nan
    broken[j("middle_PIP")] = np.inf
    out = m.bound(target, broken)
    assert np.all(np.isfinite(out))
    assert out[j("index_PIP")] == target[j("index_PIP")]
    assert out[j("middle_PIP")] == target[j("middle_PIP")]
    assert out[j("ring_PIP")] == pytest.approx(0.4 + 0.2 * FULL_LEAD_RAD)


def test_the_bound_acts_along_each_joints_flexion_direction():
    """A joint that flexes toward its lower limit is bounded from below (its flexion sign)."""
    lower, upper = LOWER.copy(), UPPER.copy()
    k = j("index_PIP")
    lower[k], upper[k] = -upper[k], -lower[k]  # the same joint, mirrored
    m = EffortMapper(EffortConfig(smoothing_s=0.0, torque_bound=True), NAMES, lower, upper, 0.02)
    m.update(np.array([0.0]))
    measured = np.zeros(len(NAMES))
    measured[k] = -0.4
    target = measured.copy()
    target[k] = -0.9
    assert m.bound(target, measured)[k] == pytest.approx(-0.4 - 0.2 * FULL_LEAD_RAD)


def test_torque_bound_settings_are_validated():
    with pytest.raises(DexemgError, match="torque_floor"):
        load_config(effort__torque_floor=1.5)
    with pytest.raises(DexemgError, match="full_torque_effort"):
        load_config(effort__full_torque_effort=0.0)
    assert load_config(effort__torque_bound=True).effort.torque_bound


def test_the_loop_refuses_the_bound_on_an_output_without_measured_joints(tmp_path):
    from tests.test_teleop_effort import Recorder, write_checkpoint, write_session

    files = {"session": write_session(tmp_path / "s.mcap", duration_s=1.0),
             "ckpt": write_checkpoint(tmp_path / "m.pt")}
    with pytest.raises(DexemgError, match="torque_bound needs the robot's measured joint"):
        run_loop(files, EffortPredictor(FIST), output=Recorder(), effort__torque_bound=True)
    # with the mapping off there is nothing to bound, so nothing to refuse
    run_loop(files, EffortPredictor(FIST), output=Recorder(), ticks=5,
             effort__torque_bound=True, effort__enabled=False)


def test_the_bound_reads_the_simulator_through_the_live_view_wrapper(tmp_path):
    """The simulator reports its measured joints; a wrapper that forwards to `inner` (the
    live view) is looked through; a free-moving hand closes as without the bound."""
    from dexemg_cli.sim.robot import SimRobot
    from tests.test_teleop_effort import write_checkpoint, write_session

    class Wrapper:
        def __init__(self, inner):
            self.inner = inner

    robot = SimRobot(scene="empty", realtime=False, step_s=0.02)
    assert joint_state_reader(Wrapper(robot)) == robot.measured_positions_rad
    assert joint_state_reader(Wrapper(object())) is None
    names = tuple(wave22.joint_names("right"))
    files = {"session": write_session(tmp_path / "s.mcap", duration_s=2.0),
             "ckpt": write_checkpoint(tmp_path / "m.pt")}
    loop, _, _ = run_loop(files, EffortPredictor(FIST, effort=0.0), output=robot,
                          effort__torque_bound=True)
    free = robot.measured_positions_rad(names)
    assert loop.effort.bounded_rad < 0.05  # nothing stops the fingers: at most a tracking lag
    robot.close()
    plain = SimRobot(scene="empty", realtime=False, step_s=0.02)
    run_loop(files, EffortPredictor(FIST, effort=0.0), output=plain)
    assert np.abs(free - plain.measured_positions_rad(names)).max() < 0.02
    plain.close()


def _egg_or_ball_trial(category: str, effort: float | None) -> tuple[str, float]:
    """The plan's grasp over-closed by 0.3 rad (egg) or as planned (heavy ball), its servo
    commands held by the torque bound at `effort` (None: unbounded), the default damping
    lead: (outcome, peak grip N). The benchmark's own trial (benchmarks/teleop/torque_bound.py)."""
    from benchmarks.teleop.torque_bound import grip_trial

    row = grip_trial(category, 0, effort, EffortConfig().damping_lead_s)
    return row["outcome"], row["peak_grip_n"]


def test_a_relaxed_effort_places_the_egg_that_the_unbounded_grip_crushes():
    outcome, peak_n = _egg_or_ball_trial("fragile", None)
    assert outcome == "crushed" and peak_n > 160.0
    outcome, peak_n = _egg_or_ball_trial("fragile", 0.0)
    assert outcome == "success" and peak_n < 160.0  # the egg's crush force


def test_a_full_effort_leaves_a_heavy_grip_as_it_was():
    plain, plain_peak_n = _egg_or_ball_trial("heavy", None)
    full, full_peak_n = _egg_or_ball_trial("heavy", 1.0)
    assert plain == full == "success"
    assert full_peak_n == pytest.approx(plain_peak_n, rel=0.05)
