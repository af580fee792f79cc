"""EMG in the loop: intent mapping, the reacting operator, one trial through the teleop loop."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dexemg_cli.hands.human import HUMAN_JOINT_LOWER_RAD, HUMAN_JOINT_UPPER_RAD, HumanHand
from dexemg_cli.sim import bench
from dexemg_cli.sim.intent import human_posture, retarget_posture, retargeter_for
from dexemg_cli.sim.loop_spec import LoopBench
from dexemg_cli.sim.loop_trial import intent_emg_source, run_loop_trial
from dexemg_cli.sim.reaction import Observation, ReactionConfig, ReactiveOperator
from dexemg_cli.sim.scene import TABLE_TOP_Z_M
from dexemg_cli.sim.script import PLACE_CLEARANCE_M, hand_kinematics, plan_trial

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_MODEL = ROOT / "sample_data" / "emg2pose-synthetic.pt"


def _trial(category: str = "cylinder", trial: int = 0):
    setup = bench.trial_setup(bench.BenchConfig(), "trained", category, trial)
    scene = bench.build_trial_scene(setup)
    return setup, scene, bench.script_for(setup, scene)


def _operator(config: ReactionConfig, category: str = "cylinder") -> ReactiveOperator:
    setup, scene, script = _trial(category)
    kin = hand_kinematics(scene.hand)

    def replan(xy, yaw, start):
        return plan_trial(setup.obj, xy, yaw, setup.target_xy_m, scene.joint_names, "right",
                          tuple(start), kin)

    return ReactiveOperator(script, setup.obj, scene.joint_names, HumanHand.for_user(3),
                            replan, config, lead_in_s=1.0)


@pytest.mark.parametrize("category", ["tiny", "sphere"])
def test_retargeted_intent_is_near_the_planned_grasp(category):
    """The human posture of the intent, run through the real retargeter, lands near the plan:
    fingertips within 5 mm (mean) open and 16 mm (mean) closed, joints within 0.2 rad mean open
    and 0.25 rad closed. (The plan aims every fingertip at one point inside the object; the
    retargeter keeps the fingers collision-free, so the closed grasp cannot be matched exactly,
    and its fingertip pair terms close a human pinch or tripod on past the human fingertips'
    positions and wrap the other fingers of the grasping hand 20 mm beyond the human's: on the
    sphere the closed joints land 0.22 rad (mean) from the plan, 0.13 on the cube.)"""
    _, scene, script = _trial(category)
    hand = HumanHand.for_user(3)
    rt = retargeter_for(hand)
    tips = [f for f in rt.frames if f.endswith("fingertip")]
    index = {n: i for i, n in enumerate(scene.joint_names)}
    order = [index[n] for n in rt.robot.joint_names]
    for q_plan, tip_mm, joint_rad in ((script.open_rad, 5.0, 0.2),
                                      (script.closed_rad, 16.0, 0.25)):
        q_human = human_posture(q_plan, scene.joint_names, hand)
        assert q_human.shape == (20,)
        q_back = retarget_posture(q_human, scene.joint_names, hand)
        d = np.linalg.norm(rt.robot.frame_positions(q_back[order], tips)
                           - rt.robot.frame_positions(q_plan[order], tips), axis=1)
        assert d.mean() * 1e3 < tip_mm
        assert np.abs(q_back - q_plan).mean() < joint_rad


def test_intent_closes_and_squeezes_through_the_human_posture():
    op = _operator(ReactionConfig())
    a = op.attempts[0]
    t_hold = op.lead_in_s + a.start_of("transport") + 0.2
    before = op.evaluate(np.array([op.lead_in_s, t_hold]))
    assert np.allclose(before["q"][0], np.clip(a.open_h, -10, 10), atol=1e-9)
    assert before["force_n"][1].sum() > before["force_n"][0].sum()
    op.corrections.append((t_hold - op.lead_in_s - 1.0, "squeeze", 0.3))
    after = op.evaluate(np.array([t_hold]))
    flexion = (a.closed_h - a.open_h) > 0.05
    assert np.all(after["q"][0][flexion] >= before["q"][1][flexion] - 1e-12)
    assert after["force_n"][0].sum() > before["force_n"][1].sum()


def _see_lift(op: ReactiveOperator, touching: bool, object_z: float, in_wrist) -> list:
    a = op.attempts[0]
    kinds = []
    for t in np.arange(0.0, a.start_of("transport") + 0.6, 0.02):
        op.see(Observation(float(t), touching, np.array([0.0, -0.1, object_z]),
                           np.asarray(in_wrist(t), float), 0.0))
        kinds.append(op.watch(float(t)))
    return [k for k in kinds if k]


def test_operator_squeezes_when_the_fingers_have_not_closed_and_retries_a_miss():
    op = _operator(ReactionConfig(visuomotor_delay_s=0.25))
    lift = op.attempts[0].start_of("lift")
    kinds = _see_lift(op, touching=False, object_z=0.78,
                      in_wrist=lambda t: [0, -0.05 - max(0.0, t - lift) * 0.1, 0])
    assert kinds[0] == "squeeze"
    assert "retry" in kinds
    first_squeeze = op.corrections[0][0]
    assert first_squeeze >= lift + 0.25 - 1e-9  # seen only after the visuomotor delay
    assert len(op.attempts) == 2 and op.attempts[0].failed
    retry = op.attempts[1]
    assert retry.opening_from_s is not None and retry.t0_s > retry.opening_from_s
    assert op.end_s > op.attempts[0].end_s


def _see_release(op: ReactiveOperator, let_go_s: float, until_s: float) -> list:
    """Observations from the release on: the hand touches the object until `let_go_s`."""
    a = op.attempts[0]
    kinds = []
    for t in np.arange(a.start_of("release"), until_s, 0.02):
        op.see(Observation(float(t), bool(t < let_go_s), np.array([0.0, 0.15, 0.8]),
                           np.zeros(3), 0.0))
        kind = op.watch(float(t))
        if kind:
            kinds.append(kind)
    return kinds


def test_operator_waits_for_the_hand_to_let_go_before_withdrawing():
    """Still touched when the withdrawal is due: the wrist stays at the place pose, hand open
    in intent, until the hand is seen to let go, and withdraws one visuomotor delay later."""
    op = _operator(ReactionConfig(visuomotor_delay_s=0.25))
    a = op.attempts[0]
    retreat_s, planned_end_s = a.start_of("retreat"), a.end_s
    let_go_s = retreat_s + 0.3
    assert _see_release(op, let_go_s, retreat_s + 1.5) == ["wait", "withdraw"]
    place_pose, _ = a.script.wrist(a.wait_from_s - a.t0_s)
    assert retreat_s <= a.wait_from_s <= retreat_s + 0.021  # the first look a delay before it
    assert a.wait_until_s == pytest.approx(let_go_s + 0.25, abs=0.021)  # seen, then a delay
    assert op.end_s == pytest.approx(planned_end_s + a.waited_s)
    for t in (retreat_s + 0.1, let_go_s + 0.2):  # waiting: the wrist still, the hand open
        np.testing.assert_allclose(op.wrist(t)[0], place_pose, atol=1e-9)
        intent = op.evaluate(np.array([op.lead_in_s + t]))
        np.testing.assert_allclose(intent["q"][0], np.clip(a.open_h, -10, 10), atol=1e-9)
    assert np.linalg.norm(op.wrist(a.wait_until_s + 0.3)[0] - place_pose) > 0.01  # then away


def test_operator_waits_at_most_release_wait_s_and_not_when_the_hand_has_let_go():
    op = _operator(ReactionConfig(release_wait_s=0.6))
    a = op.attempts[0]
    retreat_s = a.start_of("retreat")
    assert _see_release(op, np.inf, retreat_s + 2.0) == ["wait"]  # never seen to let go
    assert a.waited_s == pytest.approx(0.6)
    op = _operator(ReactionConfig())
    assert _see_release(op, op.attempts[0].start_of("release") + 0.2, retreat_s + 1.0) == []
    assert op.attempts[0].waited_s == 0.0
    op = _operator(ReactionConfig(release_wait_s=0.0))  # the wait turned off
    assert _see_release(op, np.inf, retreat_s + 1.0) == []


def _carry(op: ReactiveOperator, slip_m, until_s: float, hang_m: float | None = None,
           holding_hang_m: float = 0.0, touching=lambda t: True,
           seen_in_wrist: bool = False) -> list:
    """Observations of an object carried in the hand from the attempt's start to `until_s`:
    where the plan's grasp holds it, moved in the hand by `slip_m(t)` (world, m); `hang_m`: a
    free digit's lowest point that far below the wrist (None: the hand's parts not seen);
    `holding_hang_m`: the same for a digit touching the object; `touching(t)`: whether the
    hand touches it; `seen_in_wrist`: the object's place in the hand is seen too (else zero,
    so the transport's slip and drop watch sees nothing)."""
    a = op.attempts[0]
    rest = np.array([0.0, -0.1, 0.78])
    in_hand = rest - (a.script.waypoints_m[a.script.phase_names.index("grasp")] - [0, 0.02, 0])
    lift_s = a.start_of("lift")
    kinds = []
    for t in np.arange(0.0, until_s, 0.02):
        held = t >= lift_s
        # the robot's wrist lags the intent by 20 mm along the path (the aim must not read
        # that as the object moving in the hand)
        wrist = op.wrist(float(t))[0] - [0.0, 0.02, 0.0]
        obj = wrist + in_hand + np.asarray(slip_m(t)) if held else rest
        low = hand_touching = None
        if hang_m is not None:
            low = wrist + np.array([[0.0, 0.0, -hang_m], [0.0, 0.0, -holding_hang_m]])
            hand_touching = np.array([False, True])
        in_wrist = obj - wrist if seen_in_wrist else np.zeros(3)  # the wrist held level
        op.see(Observation(float(t), touching(t), obj, in_wrist, 0.0, wrist, low,
                           hand_touching))
        kind = op.watch(float(t))
        if kind:
            kinds.append(kind)
    return kinds


def test_operator_aims_the_set_down_at_the_object_seen_in_the_hand():
    """An object that slid 10 mm along the hand and 20 mm down in it during the transport is
    set down where the plan sets it, onto the surface: the place (and what follows) moves by
    the slide and rises by the drop less the plan's clearance, decided on what was seen one
    visuomotor delay before the place begins and ramped in from then; the wrist intent the
    tracker and the physiology read agree."""
    op = _operator(ReactionConfig(visuomotor_delay_s=0.25))
    a = op.attempts[0]
    place_s, release_s = a.start_of("place"), a.start_of("release")
    slip_from_s = a.start_of("transport") + 0.5
    place_pose = a.script.wrist(release_s - a.t0_s)[0]

    def slip(t):
        return np.array([0.01, 0.0, -0.02]) * min(1.0, max(0.0, (t - slip_from_s) / 0.2))

    kinds = _carry(op, slip, release_s)
    assert "aim" in kinds
    aim_s = next(t for t, kind, _ in op.events if kind == "aim")
    assert aim_s == pytest.approx(place_s, abs=0.021)  # seen a delay before, acts at the place
    expected = np.array([-0.01, 0.0, 0.02 - PLACE_CLEARANCE_M])
    np.testing.assert_allclose(a.aim_m, expected, atol=1e-6)
    np.testing.assert_allclose(op.wrist(release_s)[0], place_pose + expected, atol=1e-6)
    np.testing.assert_allclose(op.wrist(aim_s - 0.01)[0], a.script.wrist(aim_s - 0.01)[0])
    intent = op.evaluate(np.array([op.lead_in_s + release_s]))
    np.testing.assert_allclose(intent["wrist_pos_m"][0], op.wrist(release_s)[0], atol=1e-9)


@pytest.mark.parametrize("moved_z_m, regrasped", [
    (-0.06, True),  # falls out of the hand on the way down: a drop, picked up again
    (-0.03, False),  # sags less than the drop distance: still in the hand
    (0.06, False),  # pushed up into the hand (a sponge pressed on the surface): not a drop
])
def test_operator_regrasps_an_object_that_falls_out_of_the_hand_during_the_place(moved_z_m,
                                                                                 regrasped):
    """The place is watched up to the release, as the judge has it: an object that falls
    `SLIP_DISTANCE_M` below where it hung under the wrist is seen (one delay later) and picked
    up again where it lies; one set onto the surface or pressed up into the hand only rises in
    it and is left alone."""
    op = _operator(ReactionConfig(visuomotor_delay_s=0.25, aim_set_down=False))
    a = op.attempts[0]
    fall_s = a.start_of("place") + 0.1

    def fall(t):
        return np.array([0.0, 0.0, moved_z_m]) * min(1.0, max(0.0, (t - fall_s) / 0.1))

    kinds = _carry(op, fall, a.start_of("release"))
    assert (kinds == ["retry"]) is regrasped, kinds
    if regrasped:
        t_retry, _, phase = op.events[-1]
        assert phase == "place"
        assert t_retry >= fall_s + 0.25  # seen a visuomotor delay after it fell
        assert op.grasps() == 2 and a.failed


def test_operator_sees_a_drop_on_the_tick_it_looks_to_aim():
    """The look that aims the set-down is a look like any other: an object that fell out of
    the hand just before it (nothing to aim) is seen dropped then, not a tick later."""
    op = _operator(ReactionConfig(visuomotor_delay_s=0.25))
    a = op.attempts[0]
    ticks = np.arange(0.0, a.start_of("place"), 0.02)  # _carry's looks
    look_s = float(ticks[ticks >= a.start_of("place") - 0.25][0])  # the aim's look
    fell_s = look_s - 0.005  # after the last look before it

    kinds = _carry(op, lambda t: np.array([0.0, 0.0, -0.06]) * (t >= fell_s),
                   look_s + 0.1, touching=lambda t: t < fell_s, seen_in_wrist=True)
    assert kinds == ["retry"]
    t_retry, _, _ = op.events[-1]
    assert t_retry == pytest.approx(look_s + 0.25, abs=1e-6)  # the aim's look saw it
    assert a.aimed and a.aim_m is None


def _hang_below_surface(op: ReactiveOperator, below_m: float) -> float:
    """The hang (lowest point below the wrist) that puts a digit `below_m` under the surface
    at the plan's set-down: the plan lowers the wrist to its grasp height plus the floor and
    the clearance, onto a floor as high above the table."""
    a = op.attempts[0]
    grasp_z = a.script.waypoints_m[a.script.phase_names.index("lift")][2]
    return grasp_z + PLACE_CLEARANCE_M - TABLE_TOP_Z_M + below_m


@pytest.mark.parametrize("slip_m, below_m, rise_m", [
    ((0.0, 0.0, 0.0), 0.012, 0.012),  # held as planned, a digit 12 mm under the surface
    ((0.0, 0.0, -0.02), 0.008, 0.02 - PLACE_CLEARANCE_M),  # the object's own drop is larger
    ((0.0, 0.0, -0.02), 0.018, 0.018),  # the digit's is larger
])
def test_operator_sets_a_free_digit_hanging_below_the_object_onto_the_surface(slip_m, below_m,
                                                                              rise_m):
    """A free digit seen hanging below what the hand holds (a decoded thumb curled under an
    egg, not touching it) would meet the surface first and be pushed up into the object by the
    rest of the descent: the set-down rises until that digit comes down onto the surface, or as
    the object's own drop asks, whichever is more. A digit holding the object lower still (a
    pinching fingertip) slides along it and does not count."""
    op = _operator(ReactionConfig())
    a = op.attempts[0]
    release_s = a.start_of("release")
    look_s = a.start_of("place") - op.config.visuomotor_delay_s
    assert not op.looks_at_hand(look_s - 0.02) and op.looks_at_hand(look_s)
    kinds = _carry(op, lambda t: slip_m, release_s, _hang_below_surface(op, below_m),
                   holding_hang_m=_hang_below_surface(op, below_m + 0.01))
    assert not op.looks_at_hand(look_s)  # looked once: the aim is taken
    assert "aim" in kinds
    np.testing.assert_allclose(a.aim_m, [0.0, 0.0, rise_m], atol=1e-6)
    np.testing.assert_allclose(op.wrist(release_s)[0],
                               a.script.wrist(release_s - a.t0_s)[0] + [0.0, 0.0, rise_m],
                               atol=1e-6)


@pytest.mark.parametrize("free_below_m, holding_below_m", [
    (-0.004, -0.004),  # the whole hand clear of the surface
    (-0.004, 0.015),  # only a digit holding the object reaches below it
])
def test_operator_does_not_raise_a_set_down_for_a_free_hand_clear_of_the_surface(
        free_below_m, holding_below_m):
    op = _operator(ReactionConfig())
    a = op.attempts[0]
    kinds = _carry(op, lambda t: (0.0, 0.0, 0.0), a.start_of("release"),
                   _hang_below_surface(op, free_below_m),
                   holding_hang_m=_hang_below_surface(op, holding_below_m))
    assert "aim" not in kinds and a.aim_m is None


def _push_with_hang(config: ReactionConfig, higher_m: float) -> tuple[ReactiveOperator, list]:
    """An operator whose grasp is followed by packaging's push, watched with the open hand's
    lowest point `higher_m` above where the plan puts it (curled fingers: positive)."""
    from dexemg_cli.sim import tasks
    from dexemg_cli.sim.script import PUSH_TIP_CLEARANCE_M

    setup, scene, script = _trial()
    op = _operator(config)
    push = op.append(tasks.push_script(scene, script, np.array([0.0, 0.16])),
                     op.attempts[0].end_s)
    push_z = push.script.wrist(push.script.phase_starts_s[push.script.phase_names.index("push")])
    hang = push_z[0][2] - (TABLE_TOP_Z_M + PUSH_TIP_CLEARANCE_M) - higher_m
    kinds = []
    for t in np.arange(push.t0_s, push.end_s, 0.02):
        wrist = op.wrist(float(t))[0]
        low = wrist + np.array([[0.0, 0.0, -hang]])
        op.see(Observation(float(t), False, np.array([0.0, 0.16, 0.8]), np.zeros(3), 0.0,
                           wrist, low if op.looks_at_hand(float(t)) else None,
                           np.array([False])))
        kind = op.watch(float(t))
        if kind:
            kinds.append(kind)
    return op, kinds


def test_operator_lowers_a_push_its_curled_fingers_would_ride_over_the_wall():
    """Decoded fingers that curl hold the pushing hand's lowest point higher than the plan's
    straight fingertips: seen as the hand comes down behind the box, the push (and what
    follows) is lowered by that much, in full when the push begins."""
    op, kinds = _push_with_hang(ReactionConfig(), 0.010)
    push = op.attempts[-1]
    assert kinds == ["aim"]
    np.testing.assert_allclose(push.aim_m, [0.0, 0.0, -0.010], atol=1e-6)
    push_s = push.start_of("push")
    assert push.aim_s + op.config.ramp_s == pytest.approx(push_s, abs=0.021)
    np.testing.assert_allclose(op.wrist(push_s + 0.5)[0],
                               push.script.wrist(push_s + 0.5 - push.t0_s)[0] + push.aim_m,
                               atol=1e-6)


@pytest.mark.parametrize("higher_m, config", [
    (-0.01, ReactionConfig()),  # lower than planned: never raised
    (0.003, ReactionConfig()),  # too small to see
    (0.010, ReactionConfig(aim_push=False)),  # turned off
])
def test_operator_does_not_aim_a_push_the_plan_already_makes(higher_m, config):
    op, kinds = _push_with_hang(config, higher_m)
    assert kinds == [] and op.attempts[-1].aim_m is None


@pytest.mark.parametrize("slip_m, config", [
    ((0.0, 0.0, 0.0), ReactionConfig()),  # where the plan holds it: nothing to aim
    ((0.0, 0.0, +0.015), ReactionConfig()),  # higher in the hand: let go higher, not pushed
    ((0.0, 0.0, -0.009), ReactionConfig()),  # within the plan's clearance (and the 5 mm)
    ((0.003, 0.003, 0.0), ReactionConfig()),  # a slide too small to see
    ((0.0, 0.0, -0.02), ReactionConfig(aim_set_down=False)),  # turned off
])
def test_operator_does_not_aim_a_set_down_the_plan_already_makes(slip_m, config):
    op = _operator(config)
    a = op.attempts[0]
    release_s = a.start_of("release")
    kinds = _carry(op, lambda t: slip_m, release_s)
    assert "aim" not in kinds and a.aim_m is None
    np.testing.assert_allclose(op.wrist(release_s)[0], a.script.wrist(release_s - a.t0_s)[0])


def test_open_loop_operator_never_reacts():
    op = _operator(ReactionConfig(enabled=False))
    lift = op.attempts[0].start_of("lift")
    kinds = _see_lift(op, touching=False, object_z=0.78,
                      in_wrist=lambda t: [0, -0.05 - max(0.0, t - lift) * 0.1, 0])
    assert kinds == [] and op.corrections == [] and len(op.attempts) == 1


def test_operator_tightens_and_regrasps_when_a_held_step_loses_the_object():
    """A step taken with the object in the hand (a wiping stroke) is watched like a transport:
    a creeping object gets a tighten, a lost one (the drop distance) a re-grasp, both seen one
    visuomotor delay late; the re-grasp is a new pick, counted against the retry budget."""
    from dexemg_cli.sim.script import TrialScript

    op = _operator(ReactionConfig(visuomotor_delay_s=0.25, retries=1))
    pick = op.attempts[0]
    wrist, quat = pick.script.wrist(pick.script.duration_s)
    stroke = TrialScript(np.stack([wrist, wrist + [0.14, 0.0, 0.0]]), np.stack([quat, quat]),
                         ("sweep",), (0.0,), 1.0, pick.script.open_rad, pick.script.closed_rad)
    t0 = pick.end_s
    op.append(stroke, t0, grip=True)
    kinds = []
    for t in np.arange(t0, t0 + 1.0, 0.02):
        creep_m = max(0.0, t - t0 - 0.2) * 0.1  # creeps at 0.1 m/s from 0.2 s into the stroke
        op.see(Observation(float(t), True, np.array([0.0, 0.1, 0.78]),
                           np.array([0.0, -0.05 - creep_m, 0.08]), 0.0))
        kind = op.watch(float(t))
        if kind:
            kinds.append(kind)
    assert kinds == ["tighten", "retry"]
    (t_tight, _, phase_tight), (t_retry, _, phase_retry) = op.events
    assert phase_tight == phase_retry == "sweep"
    assert t_tight >= t0 + 0.2 + 0.12 + 0.25 - 1e-9  # 12 mm of creep, seen a delay later
    assert t_retry >= t0 + 0.2 + 0.4 + 0.25 - 1e-9  # 40 mm: lost, seen a delay later
    assert op.corrections[0][1] == "tighten"
    assert op.attempts[1].failed and op.grasps() == 2
    regrasp = op.attempts[-1]
    assert "transport" in regrasp.script.phase_names
    assert regrasp.opening_from_s == pytest.approx(t_retry, abs=1e-3)
    intent = op.evaluate(np.linspace(0.0, op.lead_in_s + op.end_s, 400))
    assert all(np.all(np.isfinite(v)) for v in intent.values())
    assert np.all(intent["q"] <= HUMAN_JOINT_UPPER_RAD + 1e-12)
    assert np.all(intent["q"] >= HUMAN_JOINT_LOWER_RAD - 1e-12)
    # the budget is spent: losing the re-grasped object as well is given up
    op.retry(t_retry + 0.5, op._history[-1])
    assert op.attempts[-1] is regrasp and regrasp.failed


def test_intent_emg_source_uses_the_record_physiology():
    """Same engine as `record --source synthetic`: the user's donning and delay, 500 Hz."""
    from dexemg_cli.clock import SimulatedClock
    from dexemg_cli.sim.emg_draw import EmgUser

    clock = SimulatedClock()
    op = _operator(ReactionConfig())
    src = intent_emg_source(EmgUser(3, 0).synth_config(60.0), op, clock)
    src.start()
    assert src.read(0.0) == []
    clock.advance_ns(100_000_000)
    chunks = src.read(0.0)
    assert sum(len(c.values) for c in chunks) == 50 and chunks[0].values.shape[1] == 8
    assert src.engine.setup.armband_rotation_deg == 5.0  # the held-out user's donning
    assert np.all(np.isfinite(chunks[0].values))


@pytest.mark.skipif(not SAMPLE_MODEL.exists(), reason="sample model not shipped")
def test_closed_loop_trial_runs_through_the_teleop_loop():
    setup = bench.trial_setup(bench.BenchConfig(), "trained", "sphere", 1)
    r = run_loop_trial(setup, LoopBench(model=SAMPLE_MODEL))
    d = r.as_dict()
    teleop = d["teleop"]
    # the loop ran at 50 Hz on EMG for the whole trial (lead-in included)
    assert teleop["ticks"] >= 50 * (d["sim_time_s"] - 0.05) * 0.98
    assert teleop["samples"] >= 500 * (d["sim_time_s"] - 0.1) * 0.98
    assert teleop["frames"] > 0 and teleop["update_ms_p99"] > 0
    assert teleop["states"].get("ok", 0) >= teleop["ticks"] - 2
    for key in ("clamped", "rate_limited", "collisions_rejected", "missed_ticks",
                "emg_nonfinite", "predictions_rejected"):
        assert key in teleop
    # every command that reached the simulator was finite and within the joint limits
    assert d["commands"]["commands"] == teleop["ticks"]
    assert d["commands"]["nonfinite"] == 0
    assert d["commands"]["max_limit_excess_rad"] <= 1e-9
    assert {k: d["emg_user"][k] for k in ("user", "session", "armband_rotation_deg")} == {
        "user": 3, "session": 0, "armband_rotation_deg": 5.0}
    assert d["emg_user"]["seed"] != 3000  # its own draw, not the session's
    assert d["outcome"] in ("success", "drop", "miss", "misplaced")
    assert d["attempts_used"] >= 1


def test_loop_table_counts_one_shot_and_with_retry():
    from dexemg_cli.sim.loop_results import LoopTrialResult
    from dexemg_cli.sim.loop_tables import loop_table

    def row(success, attempts, first_grasped, first_dropped):
        result = bench.TrialResult("emg-closed", "trained", "tiny", "cube", 0, True, False,
                                   success, "success" if success else "misplaced", 0.0, 0.05,
                                   7.0, 1.0)
        return LoopTrialResult(result, attempts, success and attempts == 1, first_grasped,
                               first_dropped, (), {}, {}, {}, 0.1, -0.05)

    table = loop_table([row(True, 1, True, False), row(True, 2, True, True),
                        row(False, 3, False, False)])
    cell = table["emg-closed"]["trained"]["overall"]
    assert cell["trials"] == 3
    assert cell["one_shot_sr"] == 1 / 3 and cell["sr"] == 2 / 3
    assert cell["one_shot_dr"] == 1 / 2  # one drop among the two first-attempt grasps
    assert cell["attempts_mean"] == 2.0
    assert cell["hold_error_rad"] == pytest.approx(0.1)


@pytest.mark.skipif(not SAMPLE_MODEL.exists(), reason="sample model not shipped")
def test_packaging_runs_through_the_teleop_loop():
    from dexemg_cli.sim.loop_tasks import run_loop_packaging

    trial = run_loop_packaging(1, LoopBench(model=SAMPLE_MODEL))
    result, teleop = trial.result, trial.teleop.as_dict()
    assert result.task == "packaging" and result.object_name == "can_66mm"
    assert 1 <= result.attempts <= 2
    assert result.one_shot <= result.with_retry == result.execution
    assert teleop["ticks"] >= 50 * (result.sim_time_s - 0.05) * 0.98
    assert teleop["emg_nonfinite"] == 0 and teleop["predictions_rejected"] == 0


@pytest.mark.skipif(not SAMPLE_MODEL.exists(), reason="sample model not shipped")
def test_wiping_runs_through_the_teleop_loop():
    # trial 13 of the shipped model (retrained on the labels with the pinky's wrap squeeze):
    # a trial in which the sponge is grasped, carried and then lost in the first stroke; in
    # most others the decoded grasp loses it in the transport, before any stroke
    from dexemg_cli.sim.loop_spec import control_spec
    from dexemg_cli.sim.loop_tasks import run_loop_wiping

    # emg-closed as the table runs it: the effort mapping off (it is its own row)
    spec = control_spec(LoopBench(model=SAMPLE_MODEL), "emg-closed")
    # trial 10: the sponge falls out of the hand on the way down to the press, 80 mm up; the
    # operator sees it fall and picks it up again (no sweep begins on the hand that lost it)
    fell = run_loop_wiping(10, spec)
    assert fell.picks[0].grasped and fell.picks[0].sweep is None
    assert ("retry", "place") in [(kind, phase) for _, kind, phase in fell.reactions]
    assert fell.result.attempts == 2
    trial = run_loop_wiping(13, spec)
    result, teleop = trial.result, trial.teleop.as_dict()
    assert result.task == "wiping" and result.object_name == "sponge"
    assert 1 <= result.attempts <= 2 and 0.0 <= result.coverage <= 1.0
    assert result.one_shot <= result.with_retry == result.execution
    assert teleop["ticks"] >= 50 * (result.sim_time_s - 0.05) * 0.98
    assert teleop["emg_nonfinite"] == 0 and teleop["predictions_rejected"] == 0
    # the decoded grip loses the sponge on the first stroke: the operator tightens on the
    # creep and re-grasps once it sees it lost, both in the sweep, through EMG only
    first = trial.picks[0]
    assert first.grasped and first.sweep is not None and first.sweep.lost_how == "slip"
    assert first.sweep.lost_s is not None
    kinds = [(kind, phase) for _, kind, phase in trial.reactions]
    assert ("tighten", "sweep") in kinds and ("retry", "sweep") in kinds
    assert kinds.index(("tighten", "sweep")) < kinds.index(("retry", "sweep"))
    retry_s = next(t for t, kind, _ in trial.reactions if kind == "retry")
    assert retry_s >= first.sweep.lost_s  # seen after it happened, not before
    assert result.attempts == 2 and len(trial.picks) == 2
    # every command the simulator received was finite and within the joint limits
    assert trial.commands.commands == teleop["ticks"]
    assert trial.commands.nonfinite == 0
    assert trial.commands.max_limit_excess_rad <= 1e-9
    assert set(trial.phase_error) >= {"grasp", "lift", "sweep"}


@pytest.mark.skipif(not SAMPLE_MODEL.exists(), reason="sample model not shipped")
def test_sim_bench_cli_runs_the_loop_rows_beside_the_oracle(tmp_path: Path,
                                                            shared_bank_sessions):
    """`dexemg sim bench --model CKPT --loop`: the loop rows join the oracle's table and the
    JSON report keeps every loop trial's teleop statistics."""
    import json

    from typer.testing import CliRunner

    from dexemg_cli.cli import app

    runner = CliRunner()
    out = tmp_path / "bench"
    r = runner.invoke(app, ["sim", "bench", "--model", str(SAMPLE_MODEL), "--loop",
                            "--trials", "1", "--conditions", "trained", "--categories",
                            "sphere", "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert "through the teleop loop" in r.output and "emg-closed" in r.output
    report = json.loads((out / "bench.json").read_text())
    controls = {t["controller"] for t in report["trials"]}
    assert {"oracle", "emg", "glove", "emg-open", "emg-closed"} <= controls
    assert len(report["loop"]["trials"]) == 3  # glove, emg-open, emg-closed
    # each EMG row is compared with the glove, its ceiling
    assert {(c["a"], c["b"]) for c in report["loop"]["comparisons"]} == {
        ("emg-open", "glove"), ("emg-closed", "glove")}
    assert all(t["teleop"]["ticks"] > 0 for t in report["loop"]["trials"])
    assert report["loop"]["table"]["emg-closed"]["trained"]["overall"]["trials"] == 1
    assert report["loop"]["emg_user"] == {"user": 3, "session": 0}  # the held-out user
    no_model = runner.invoke(app, ["sim", "bench", "--loop", "--trials", "1"])
    assert no_model.exit_code == 2 and "--loop needs --model" in no_model.output


def test_cli_emg_user_picks_whose_emg_the_loop_decodes(tmp_path):
    """`sim bench --loop --emg-user 7:0`: another person's table (to choose between draws
    without the reported person); a malformed or loop-less --emg-user is refused up front."""
    import json

    from typer.testing import CliRunner

    from dexemg_cli.cli import app

    runner = CliRunner()
    base = ["sim", "bench", "--model", str(SAMPLE_MODEL), "--trials", "1", "--conditions",
            "trained", "--categories", "sphere", "--no-glove"]
    for bad, why in ((["--loop", "--emg-user", "seven"], "expected USER or USER:SESSION"),
                     (["--loop", "--emg-user", "7:0:1"], "expected USER or USER:SESSION"),
                     (["--loop", "--emg-user", "-1"], "0 to 10000"),
                     (["--emg-user", "7"], "--emg-user needs --loop")):
        r = runner.invoke(app, [*base, *bad])
        assert r.exit_code == 2 and why in r.output and "Traceback" not in r.output, r.output
    out = tmp_path / "bench"
    r = runner.invoke(app, [*base, "--loop", "--emg-user", "7", "-o", str(out)])
    assert r.exit_code == 0, r.output
    report = json.loads((out / "bench.json").read_text())
    assert report["loop"]["emg_user"] == {"user": 7, "session": 0}
    assert {t["emg_user"]["user"] for t in report["loop"]["trials"]} == {7}


def _emg_of(config, seconds: float = 1.0) -> np.ndarray:
    from dexemg_cli.synth.generate import SyntheticStream

    return SyntheticStream(config, start_ns=0).read(seconds)["emg_uV"]


def test_each_trial_of_a_cell_draws_its_own_emg_and_the_same_trial_the_same():
    """Trials 0 and 1 of one cell: different donning and noise (the hold error can vary across
    trials); trial 0 twice: the same EMG to the bit. The person and armband rotation stay."""
    from dexemg_cli.sim.emg_draw import EmgUser
    from dexemg_cli.sim.loop_trial import grasp_trial_key
    from dexemg_cli.synth.engine import SynthEngine

    config = bench.BenchConfig()
    keys = [grasp_trial_key(bench.trial_setup(config, "trained", "sphere", k)) for k in (0, 1)]
    user = EmgUser(3, 0)
    first, second = (user.synth_config(2.0, trial=k) for k in keys)
    assert first.seed != second.seed
    assert user.synth_config(2.0, trial=keys[0]) == first
    a, b, again = _emg_of(first), _emg_of(second), _emg_of(user.synth_config(2.0, keys[0]))
    assert np.array_equal(a, again)
    assert not np.allclose(a, b)
    e1, e2 = SynthEngine(first), SynthEngine(second)
    assert e1.setup.armband_rotation_deg == e2.setup.armband_rotation_deg == 5.0
    assert e1.setup.longitudinal_shift_mm != e2.setup.longitudinal_shift_mm
    assert np.array_equal(e1.physiology.mvc_amplitude_uV, e2.physiology.mvc_amplitude_uV)


def _loop_emg(config: ReactionConfig, ticks: int, physiology: str | None = None):
    """Drive the loop's EMG source on a simulated clock for `ticks` 20 ms ticks while the
    operator sees a hand that never touches the object (a squeeze in the lift); returns the
    EMG sample times (trial time, s), the EMG and the trial times of every observation.
    `physiology`: the synthetic EMG's (default: the configuration's default)."""
    import dataclasses

    from dexemg_cli.clock import SimulatedClock
    from dexemg_cli.sim.emg_draw import EmgUser
    from dexemg_cli.sim.loop_trial import EMG_LEAD_S

    setup, scene, script = _trial("cylinder")
    kin = hand_kinematics(scene.hand)

    def replan(xy, yaw, start):
        return plan_trial(setup.obj, xy, yaw, setup.target_xy_m, scene.joint_names, "right",
                          tuple(start), kin)

    op = ReactiveOperator(script, setup.obj, scene.joint_names, HumanHand.for_user(3), replan,
                          config, lead_in_s=1.0, emg_lookahead_s=EMG_LEAD_S)
    clock = SimulatedClock()
    synth = EmgUser(3, 0).synth_config(60.0, trial=(0, 0, 0))
    if physiology is not None:
        synth = dataclasses.replace(synth, physiology=physiology)
    src = intent_emg_source(synth, op, clock)
    src.start()
    t0 = clock.now_ns()
    times, values, seen = [], [], []
    rest = np.array([setup.object_xy_m[0], setup.object_xy_m[1], 0.02])
    for _ in range(ticks):
        clock.advance_ns(20_000_000)
        for chunk in src.read(0.0):
            times.append((chunk.t_ns - t0) / 1e9 - 1.0)
            values.append(chunk.values)
        t_s = (clock.now_ns() - t0) / 1e9 - 1.0
        op.see(Observation(t_s, False, rest, np.zeros(3), 0.0))
        seen.append(t_s)
        op.watch(t_s)
    return np.concatenate(times), np.concatenate(values), op, seen


@pytest.mark.parametrize("physiology", ["v1", "v2"])
def test_seen_to_emg_delay_is_exactly_the_visuomotor_delay(physiology):
    """A squeeze decided on what the operator saw at the lift's first tick reaches the EMG
    exactly one visuomotor delay later: the closed-loop EMG equals the open-loop EMG (same
    draw) until then, and differs from then on. v1's EMG follows its excitation sample by
    sample (to within 2 samples, the derivatives); v2's motor units take their drive at the
    start of each 20 ms control step, so its EMG changes at the first step after that (and
    never before)."""
    reaction = ReactionConfig(ramp_s=0.02)
    _, _, script = _trial("cylinder")
    lift_s = script.phase_starts_s[script.phase_names.index("lift")]
    ticks = int((1.0 + lift_s + 0.6) / 0.02)
    t_s, closed, op, seen = _loop_emg(reaction, ticks, physiology)
    _, open_loop, _, _ = _loop_emg(ReactionConfig(enabled=False), ticks, physiology)
    assert op.events and op.events[0][1] == "squeeze"
    seen_s = next(t for t in seen if op.attempts[0].phase(t) == "lift")  # first lift view
    onset_s = t_s[np.argmax(np.any(closed != open_loop, axis=1))]
    late_s = onset_s - (seen_s + reaction.visuomotor_delay_s)
    if physiology == "v1":
        assert abs(late_s) <= 2 / 500 + 1e-9
    else:
        assert -2 / 500 - 1e-9 <= late_s <= 0.020 + 2 / 500 + 1e-9, late_s
    assert abs(op.events[0][0] - (seen_s + reaction.visuomotor_delay_s)) < 1e-6


def test_loop_discrimination_compares_commanded_holds_with_the_plans():
    """Per control and condition: the commanded hold postures of two categories half as far
    apart as their plans give a share of 0.5; trials that never held do not count."""
    from dexemg_cli.sim.loop_results import LoopTrialResult
    from dexemg_cli.sim.loop_tables import loop_discrimination

    def row(category, posture, plan):
        result = bench.TrialResult("emg-closed", "trained", category, "x", 0, True, False,
                                   True, "success", 0.0, 0.05, 7.0, 1.0)
        return LoopTrialResult(result, 1, True, True, False, (), {}, {}, {}, 0.1, -0.05,
                               hold_posture_rad=posture, hold_plan_rad=plan)

    rows = [row("cylinder", (0.1, 0.0), (0.2, 0.0)), row("cylinder", (0.1, 0.0), (0.2, 0.0)),
            row("sphere", (0.0, 0.0), (0.0, 0.0)), row("tiny", (), ())]
    d = loop_discrimination(rows)["emg-closed"]["trained"]
    assert d["categories"] == ["cylinder", "sphere"]
    assert d["pairs"]["cylinder/sphere"]["share"] == pytest.approx(0.5)


def _hold_emg_rms(op: ReactiveOperator, from_s: float, to_s: float) -> np.ndarray:
    """Per-channel EMG RMS (8,) over trial times [from_s, to_s) of `op`'s intent (user 3,
    session 0, one fixed draw)."""
    from dexemg_cli.clock import SimulatedClock
    from dexemg_cli.sim.emg_draw import EmgUser

    clock = SimulatedClock()
    src = intent_emg_source(EmgUser(3, 0).synth_config(60.0, trial=(0, 0, 0)), op, clock)
    src.start()
    t0 = clock.now_ns()
    clock.advance_ns(int((op.lead_in_s + to_s + 0.05) * 1e9))
    chunks = src.read(0.0)
    t = np.concatenate([(c.t_ns - t0) / 1e9 - op.lead_in_s for c in chunks])
    emg = np.concatenate([c.values for c in chunks])
    window = (t >= from_s) & (t < to_s)
    return np.sqrt(np.mean(emg[window] ** 2, axis=0))


def test_a_squeeze_raises_the_grip_force_intent_and_the_emg_not_only_the_posture():
    """A squeeze adds half the holding force (its own gain, beside the posture's): with the
    posture left as it was, the fingertip forces fed to the physiology rise 1.5× and so does
    the EMG of the hold (same draw); the force gain stops at its cap."""
    op = _operator(ReactionConfig())
    a = op.attempts[0]
    hold_s = a.start_of("transport") + 0.2
    t = np.array([op.lead_in_s + hold_s])
    before = op.evaluate(t)
    op.corrections.append((hold_s - 1.0, "squeeze", 0.0))  # grip force only, no more flexion
    after = op.evaluate(t)
    assert np.array_equal(after["q"], before["q"])
    assert after["force_n"].sum() == pytest.approx(1.5 * before["force_n"].sum())
    for k in range(8):
        op.corrections.append((hold_s - 0.9 + 0.01 * k, "tighten", 0.0))
    assert float(op.force_gain(np.array([hold_s]))[0]) == pytest.approx(3.0)
    plain = _operator(ReactionConfig())
    squeezed = _operator(ReactionConfig())
    squeezed.corrections.append((hold_s - 1.0, "squeeze", 0.0))
    window = (hold_s - 0.6, hold_s)
    rms_plain = _hold_emg_rms(plain, *window)
    rms_squeezed = _hold_emg_rms(squeezed, *window)
    assert rms_squeezed.mean() > 1.1 * rms_plain.mean()


def test_control_names_compose_effort_and_latch_suffixes():
    """`+effort` (emg-closed only) and `+latch` (any EMG row) are suffixes on one mechanism:
    each sets its teleop option, the base control decides the reactions, and a latched effort
    row is compared with the latched row without effort."""
    from dexemg_cli.errors import DexemgError
    from dexemg_cli.sim.loop_control import run_loop_benchmark
    from dexemg_cli.sim.loop_spec import control_spec, parse_control
    from dexemg_cli.sim.loop_tables import loop_comparisons

    assert parse_control("emg-closed+effort+latch") == ("emg-closed", True, True)
    assert parse_control("emg-open+latch") == ("emg-open", False, True)
    assert parse_control("glove") == ("glove", False, False)
    s = control_spec(LoopBench(model=SAMPLE_MODEL), "emg-closed+effort+latch")
    assert s.reaction.enabled and s.teleop_config.effort.enabled and s.teleop_config.latch.enabled
    s = control_spec(LoopBench(model=SAMPLE_MODEL), "emg-open+latch")
    assert not s.reaction.enabled and not s.teleop_config.effort.enabled
    for bad in ("emg-open+effort", "glove+latch", "emg-closed+latch+effort", "emg-half"):
        with pytest.raises(DexemgError, match="unknown loop control"):
            run_loop_benchmark(bench.BenchConfig(), LoopBench(model=SAMPLE_MODEL), (bad,))
    cell = {"trained": {"overall": {"trials": 10, "successes": 5, "one_shot_successes": 4}}}
    pairs = {(c["a"], c["b"]) for c in loop_comparisons(
        {"emg-closed+latch": cell, "emg-closed+effort+latch": cell})}
    assert ("emg-closed+effort+latch", "emg-closed+latch") in pairs


def test_effort_switch_adds_the_effort_row_and_only_it_maps_effort():
    from dexemg_cli.sim.loop_spec import EFFORT_CONTROL, control_spec, emg_controls, loop_controls

    spec = LoopBench(model=SAMPLE_MODEL)
    assert emg_controls(spec) == ("emg-open", "emg-closed")
    with_effort = LoopBench(model=SAMPLE_MODEL, effort=True)
    assert loop_controls(with_effort) == ("glove", "emg-open", "emg-closed", EFFORT_CONTROL)
    for control, reacts, maps in (("emg-open", False, False), ("emg-closed", True, False),
                                  (EFFORT_CONTROL, True, True), ("glove", True, False)):
        s = control_spec(with_effort, control)
        assert (s.reaction.enabled, s.teleop_config.effort.enabled) == (reacts, maps), control


@pytest.mark.skipif(not SAMPLE_MODEL.exists(), reason="sample model not shipped")
def test_without_an_effort_output_the_effort_row_commands_what_emg_closed_does(tmp_path):
    """With a checkpoint without an effort output (the shipped ridge with its effort columns
    removed, as files older than the effort output were written), emg-closed+effort's trial is
    emg-closed's to the bit (same EMG draw, same commands, no effort statistics)."""
    import dataclasses

    from dexemg_cli.model import load_checkpoint, save_checkpoint
    from dexemg_cli.sim.loop_spec import EFFORT_CONTROL, control_spec

    ridge = load_checkpoint(SAMPLE_MODEL.with_name("ridge-synthetic.pt"))
    plain = tmp_path / "ridge-no-effort.pt"
    save_checkpoint(dataclasses.replace(ridge, baseline={
        k: v for k, v in ridge.baseline.items() if not k.startswith("effort_")}), plain)
    assert not load_checkpoint(plain).has_effort
    setup = bench.trial_setup(bench.BenchConfig(), "trained", "sphere", 0)
    spec = LoopBench(model=plain, effort=True)
    servo: dict[str, list] = {"emg-closed": [], EFFORT_CONTROL: []}
    runs = {}
    for control in servo:
        runs[control] = run_loop_trial(
            setup, control_spec(spec, control), control, until_s=1.0,
            on_tick=lambda scene, t, c=control: servo[c].append(scene.data.ctrl.copy()))
    a, b = runs["emg-closed"], runs[EFFORT_CONTROL]
    assert b.result.controller == EFFORT_CONTROL
    assert len(servo["emg-closed"]) == len(servo[EFFORT_CONTROL]) > 50
    assert np.array_equal(np.array(servo["emg-closed"]), np.array(servo[EFFORT_CONTROL]))
    assert a.reactions == b.reactions and b.teleop.effort is None
    assert a.teleop.frames == b.teleop.frames > 0


class _ConstantEffort:
    """The real predictor of the checkpoint plus a constant decoded effort (an outside
    implementation of teleop's Predictor protocol): what a checkpoint with an effort output
    gives the loop."""

    def __init__(self, inner, effort: float) -> None:
        self.inner, self.value = inner, effort
        self.effort: np.ndarray | None = None

    def push(self, emg_uV):
        frames = self.inner.push(emg_uV)
        self.effort = np.full(len(frames), self.value)
        return frames

    def reset(self, theta0_rad=None):
        self.inner.reset(theta0_rad)


@pytest.mark.skipif(not SAMPLE_MODEL.exists(), reason="sample model not shipped")
def test_the_effort_row_closes_the_hand_beyond_the_decoded_pose_within_the_limits(monkeypatch):
    from dexemg_cli.sim.loop_spec import EFFORT_CONTROL, control_spec
    from dexemg_cli.teleop import runner
    from dexemg_cli.teleop.config import EffortConfig

    real = runner.make_predictor
    monkeypatch.setattr(runner, "make_predictor",
                        lambda ckpt, mode: _ConstantEffort(real(ckpt, mode), 0.9))
    setup = bench.trial_setup(bench.BenchConfig(), "trained", "cylinder", 0)
    spec = LoopBench(model=SAMPLE_MODEL, effort=True)
    r = run_loop_trial(setup, control_spec(spec, EFFORT_CONTROL), EFFORT_CONTROL).as_dict()
    effort = r["teleop"]["effort"]
    assert effort["mapped"] and effort["closing_ticks"] > 0
    cfg = EffortConfig()
    assert effort["closure_max_rad"] == pytest.approx(
        min(cfg.max_closure_rad, cfg.gain_rad * (0.9 - cfg.baseline)), abs=1e-3)
    assert r["hold_effort"] == pytest.approx(0.9)
    assert r["commands"]["nonfinite"] == 0 and r["commands"]["max_limit_excess_rad"] <= 1e-9


def test_the_effort_row_is_compared_with_emg_closed_and_the_glove():
    from dexemg_cli.sim.loop_spec import EFFORT_CONTROL
    from dexemg_cli.sim.loop_tables import loop_comparisons

    cell = {"trials": 4, "one_shot_successes": 1, "successes": 2}
    table = {c: {"trained": {"overall": dict(cell)}}
             for c in ("glove", "emg-closed", EFFORT_CONTROL)}
    pairs = {(c["a"], c["b"]) for c in loop_comparisons(table)}
    assert pairs == {("emg-closed", "glove"), (EFFORT_CONTROL, "glove"),
                     (EFFORT_CONTROL, "emg-closed")}


def test_a_latch_control_runs_its_emg_row_with_the_grasp_latch_on():
    from dexemg_cli.errors import DexemgError
    from dexemg_cli.sim.loop_control import run_loop_benchmark
    from dexemg_cli.sim.loop_spec import LATCH, control_spec, loop_controls

    spec = LoopBench(model=SAMPLE_MODEL)
    latched = control_spec(spec, "emg-closed" + LATCH)
    assert latched.teleop_config.latch.enabled and latched.reaction.enabled
    assert not control_spec(spec, "emg-open" + LATCH).reaction.enabled
    plain = control_spec(spec, "emg-closed")
    assert plain.teleop_config is None or not plain.teleop_config.latch.enabled
    assert loop_controls(LoopBench(model=SAMPLE_MODEL, latch=True)) == (
        "glove", "emg-open+latch", "emg-closed+latch")
    with pytest.raises(DexemgError, match="unknown loop control 'glove\\+latch'"):
        run_loop_benchmark(bench.BenchConfig(trials=1), spec, ("glove" + LATCH,))
