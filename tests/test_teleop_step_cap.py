"""The safety layer's one-tick step cap: a collision projection may move a joint at most
PROJECTION_STEP_FACTOR·v_max·dt from the previous command; one that needs more keeps the
previous pose and counts a fallback. Without the cap, a projector that jumps (a bad QP solve,
a far-away collision-free pose) would be sent to the motors as a jump."""

from __future__ import annotations

import numpy as np
import pytest

from dexemg_cli.hands import wave22
from dexemg_cli.teleop.config import SafetyConfig, WatchdogConfig
from dexemg_cli.teleop.safety import PROJECTION_STEP_FACTOR, SafetyLayer

DT_S = 0.02
LOWER, UPPER = wave22.joint_limits("right")
NAMES = wave22.joint_names("right")
JOINT = NAMES.index("right_index_MCP_FE")
V_MAX_RAD_S = 4.0
CAP_RAD = PROJECTION_STEP_FACTOR * V_MAX_RAD_S * DT_S


class _Jumper:
    """A projector written against the protocol that moves one joint by `jump_rad` from the
    target on every call once armed (and reports the move); unarmed it changes nothing."""

    fallbacks = 0
    qp_failures = 0

    def __init__(self) -> None:
        self.jump_rad = 0.0

    def project(self, q_target_rad: np.ndarray, q_prev_rad: np.ndarray):
        if self.jump_rad == 0.0:
            return q_target_rad, False
        q = q_target_rad.copy()
        q[JOINT] += self.jump_rad
        return q, True


def _layer(projector: _Jumper) -> SafetyLayer:
    rest = np.clip((LOWER + UPPER) / 2, LOWER, UPPER)
    safety = SafetyConfig(max_velocity_rad_s=V_MAX_RAD_S)
    layer = SafetyLayer(NAMES, LOWER, UPPER, rest, safety, WatchdogConfig(), projector)
    layer.watchdog.feed(0)
    return layer


@pytest.mark.parametrize("factor, taken", [(0.5, True), (0.99, True), (1.5, False), (20, False)])
def test_a_projection_beyond_the_step_cap_keeps_the_previous_pose(factor: float,
                                                                  taken: bool) -> None:
    projector = _Jumper()
    layer = _layer(projector)
    hold = layer.command_rad.copy()
    projector.jump_rad = factor * CAP_RAD
    layer.step(hold, 0, DT_S)  # the target is the pose itself: only the projection moves it
    q = layer.command_rad
    assert layer.counters.collisions_rejected == 1
    if taken:
        assert q[JOINT] == pytest.approx(hold[JOINT] + factor * CAP_RAD)
        assert layer.counters.collision_fallbacks == 0
    else:
        np.testing.assert_array_equal(q, hold)
        assert layer.counters.collision_fallbacks == 1


def test_no_tick_moves_a_joint_past_the_step_cap() -> None:
    """Random targets and a projector that jumps by up to 1 rad at random: every tick's step
    stays within the cap, on ticks the projection moved the command and on the others."""
    rng = np.random.default_rng(3)
    projector = _Jumper()
    layer = _layer(projector)
    prev = layer.command_rad.copy()
    fallbacks = 0
    for k in range(200):
        projector.jump_rad = float(rng.choice([0.0, rng.uniform(-1.0, 1.0)]))
        layer.watchdog.feed(k * 20_000_000)
        layer.step(rng.uniform(LOWER, UPPER), k * 20_000_000, DT_S)
        q = layer.command_rad.copy()
        assert np.max(np.abs(q - prev)) <= CAP_RAD + 1e-12, k
        prev = q
        fallbacks = layer.counters.collision_fallbacks
    assert fallbacks > 20  # the big jumps were refused, not merely absent
