"""One joint rule for teleop's grasp layers: the grip-effort mapping and the grasp latch act on
the same flexion joints of every finger, chosen by joint name (`teleop.flexion`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dexemg_cli.hands import wave22
from dexemg_cli.hands.robot import load_robot
from dexemg_cli.hands.skeletons import FINGERS
from dexemg_cli.teleop.config import EffortConfig, LatchConfig
from dexemg_cli.teleop.effort import EffortMapper, flexion_joints
from dexemg_cli.teleop.flexion import finger_of, flexion_groups, is_flexion_joint
from dexemg_cli.teleop.latch import GraspLatch
from tests.mesh_support import mesh_hand, mesh_urdf  # noqa: F401


def _effort_groups(names, lower, upper) -> dict[str, list[str]]:
    j = EffortMapper(EffortConfig(), names, lower, upper, 0.02).joints
    return {f: [names[i] for i in j.index[j.digit == d]]
            for d, f in enumerate(FINGERS) if (j.digit == d).any()}


def _latch_groups(names) -> dict[str, list[str]]:
    latch = GraspLatch(LatchConfig(enabled=True), names)
    return {f: [names[i] for i in idx] for f, idx in zip(latch.fingers, latch._index,
                                                          strict=True)}


def test_wave22_effort_and_latch_close_the_same_joints():
    names = wave22.joint_names("right")
    lower, upper = wave22.joint_limits("right")
    effort, latch = _effort_groups(names, lower, upper), _latch_groups(names)
    assert effort == latch
    assert set(effort) == set(FINGERS)
    chosen = {n for group in effort.values() for n in group}
    # neither ad/abduction nor the pinky's palm arch opens or closes a grasp
    assert chosen == {n for n in names if not n.endswith(("_AA", "pinky_CMC"))}
    assert len(effort["thumb"]) == 3 and len(effort["pinky"]) == 3


def test_an_imported_hand_gets_the_same_joints_from_both(mesh_hand: Path):  # noqa: F811
    robot = load_robot(mesh_hand, "right")
    names = list(robot.joint_names)
    effort = _effort_groups(names, robot.lower_rad, robot.upper_rad)
    assert effort == _latch_groups(names)
    assert set(effort) == set(FINGERS)
    assert not any(n.endswith("_CMC") for group in effort.values() for n in group)


def test_the_rule_reads_names_only_with_digit_aliases_and_any_case():
    assert finger_of("rh_ff_MCP_FE") == "index" and is_flexion_joint("rh_ff_MCP_FE")
    assert finger_of("LF_PIP") == "pinky" and is_flexion_joint("lf_pip")
    assert is_flexion_joint("left_thumb_IP") and is_flexion_joint("right_thumb_CMC_FE")
    for name in ("right_index_MCP_AA", "right_pinky_CMC", "wrist_FE", "right_palm_PIP"):
        assert not is_flexion_joint(name), name
    names = ["right_index_MCP_AA", "right_pinky_CMC", "right_index_PIP", "right_thumb_IP"]
    assert {f: idx.tolist() for f, idx in flexion_groups(names).items()} == {
        "thumb": [3], "index": [2]}
    # a flexion joint whose range flexes toward its lower limit closes toward it
    j = flexion_joints(["right_index_PIP"], np.array([-1.7]), np.array([0.0]))
    assert j.sign.tolist() == [-1.0] and j.travel_rad == pytest.approx([1.7])


def test_a_hand_named_otherwise_has_no_flexion_joints_for_either():
    names = ["j1", "j2"]
    assert flexion_groups(names) == {}
    m = EffortMapper(EffortConfig(), names, np.array([0.0, 0.0]), np.array([1.5, 1.5]), 0.02)
    assert not m.usable
