"""The recording protocol's benchmark objects: the simulator's trained objects and their intents.

The table in synth/data is written from the simulator (`scripts/make_protocol_grasps.py`);
these tests recompute it from the simulator, check that a benchmark trial's operator intends
exactly those postures, and that the `objects` block grasps every trained object (and no
unseen one) with them.
"""

from __future__ import annotations

import numpy as np
import pytest

from dexemg_cli.commands.record import parse_protocol
from dexemg_cli.hands.human import HUMAN_JOINT_NAMES
from dexemg_cli.sim.hand import sim_hand
from dexemg_cli.sim.intent import operator_hand
from dexemg_cli.sim.objects import OBJECTS, get_object
from dexemg_cli.sim.protocol_grasps import object_grasps
from dexemg_cli.sim.reaction import ReactiveOperator
from dexemg_cli.sim.script import hand_kinematics, plan_trial
from dexemg_cli.synth import BENCHMARK_PRESET, SynthConfig
from dexemg_cli.synth.benchmark_objects import trained_objects
from dexemg_cli.synth.engine import SynthEngine

SPREAD_RAD = 0.08  # mean |Δq| of the operator's own trial-to-trial variation stays below this


def test_table_matches_the_simulator():
    fresh = object_grasps("trained")["objects"]
    table = trained_objects()
    assert [o.name for o in table] == [r["name"] for r in fresh]
    for obj, row in zip(table, fresh, strict=True):
        assert obj.category == row["category"] and obj.grasp == row["grasp"]
        assert obj.mass_kg == row["mass_kg"] and obj.radius_m == row["radius_m"]
        for key in ("open_rad", "closed_rad"):
            want = np.array([row[key][n] for n in HUMAN_JOINT_NAMES])
            assert np.allclose(getattr(obj, key), want, atol=2e-5), (
                f"{obj.name} {key}: rerun scripts/make_protocol_grasps.py")


def test_the_table_holds_exactly_the_trained_objects():
    trained = {o.name for o in OBJECTS if o.object_set == "trained"}
    assert {o.name for o in trained_objects()} == trained
    assert {o.category for o in trained_objects()} == {o.category for o in OBJECTS}


@pytest.mark.parametrize("name", ["can_66mm", "cube_20mm"])
def test_a_benchmark_trial_intends_the_table_posture(name):
    obj = get_object(name)
    kin = hand_kinematics(sim_hand("wave22", "right"))
    names = kin.hand.joint_names
    script = plan_trial(obj, (0.02, -0.03), 0.4, (0.2, 0.15), names, "right",
                        (0.0, -0.2, 0.95), kin)
    operator = ReactiveOperator(script, obj, names, operator_hand("right"),
                                replan=lambda *_: script)
    row = next(o for o in trained_objects() if o.name == name)
    assert np.allclose(operator.attempts[0].closed_h, row.closed_rad, atol=2e-5)
    assert np.allclose(operator.attempts[0].open_h, row.open_rad, atol=2e-5)


def test_objects_block_grasps_every_trained_object_near_its_intent():
    assert "objects" in BENCHMARK_PRESET.protocol and parse_protocol("grasp,objects")
    motion = SynthEngine(SynthConfig(user=1, duration_s=60.0, protocol=("objects",))).motion
    motion.extend_until(60.0)
    holds = [s for s in motion.segments if s.label == "grasp" and s.phase == "transport"]
    table = {o.name: o for o in trained_objects()}
    assert {s.benchmark_object for s in holds} == set(table)
    for seg in holds:
        obj = table[seg.benchmark_object]
        assert seg.object_category == obj.category and seg.grasp == obj.grasp
        q = motion.evaluate(np.array([0.5 * (seg.start_s + seg.end_s)]))["q"][0]
        assert np.mean(np.abs(q - obj.closed_rad)) < SPREAD_RAD, seg.benchmark_object


def test_category_grasps_are_not_benchmark_objects():
    motion = SynthEngine(SynthConfig(user=1, duration_s=30.0, protocol=("grasp",))).motion
    motion.extend_until(30.0)
    assert all(s.benchmark_object == "" for s in motion.segments)
