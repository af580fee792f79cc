"""SafetyProjector: leaves safe commands alone, moves colliding ones to a collision-free pose."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from dexemg_cli.hands import wave22
from dexemg_cli.teleop.projector import SafetyProjector


@pytest.fixture(scope="module")
def projector() -> SafetyProjector:
    return SafetyProjector("wave22", "right")


def _colliding(p: SafetyProjector, q_rad: np.ndarray) -> bool:
    """pinocchio's own collision loop over the checked pairs (independent of the broad phase)."""
    geom = p.robot.collision_model.copy()
    geom.removeAllCollisionPairs()
    for a, b in p.collision.pairs.checked:
        geom.addCollisionPair(pin.CollisionPair(int(a), int(b)))
    data = p.robot.model.createData()
    return bool(pin.computeCollisions(p.robot.model, data, geom, pin.GeometryData(geom),
                                      p.robot.to_pin(q_rad), False))


def _crossed() -> np.ndarray:
    """Index spread toward the middle finger, middle toward the index: they overlap."""
    names = wave22.joint_names("right")
    q = np.zeros(22)
    q[names.index("right_index_MCP_AA")] = 0.3491
    q[names.index("right_middle_MCP_AA")] = -0.3491
    return q


def test_safe_command_is_unchanged(projector: SafetyProjector) -> None:
    q = np.zeros(22)
    q[wave22.joint_names().index("right_index_PIP")] = 0.8
    out, changed = projector.project(q, np.zeros(22))
    assert not changed
    np.testing.assert_array_equal(out, q)


def test_out_of_limit_command_is_clipped(projector: SafetyProjector) -> None:
    lo, hi = wave22.joint_limits()
    out, changed = projector.project(hi + 0.5, np.zeros(22))
    assert changed and np.all(out <= hi) and np.all(out >= lo)


def test_colliding_command_is_projected_out(projector: SafetyProjector) -> None:
    q = _crossed()
    assert _colliding(projector, q)
    out, changed = projector.project(q, np.zeros(22))
    assert changed
    assert not _colliding(projector, out)
    assert projector.distance_m(out) >= 0
    lo, hi = wave22.joint_limits()
    assert np.all(out >= lo) and np.all(out <= hi)
    # the projection stays near the command (it is not just the fallback pose)
    assert np.abs(out - q).max() < 0.35


def test_random_commands_never_leave_in_collision(projector: SafetyProjector) -> None:
    rng = np.random.default_rng(0)
    lo, hi = wave22.joint_limits()
    prev = np.zeros(22)
    for _ in range(40):
        out, _ = projector.project(rng.uniform(lo, hi), prev)
        assert not _colliding(projector, out)
        prev = out


def test_a_failed_qp_is_counted_and_never_a_zero_step(monkeypatch) -> None:
    """When the QP reports no solution the projection does not pretend it took a zero step:
    the failure is counted, and a pose still in collision falls back to the previous one."""
    from dexemg_cli.retarget.qp import StepSolution
    from dexemg_cli.teleop.config import SafetyConfig, WatchdogConfig
    from dexemg_cli.teleop.safety import SafetyLayer

    p = SafetyProjector("wave22", "right")
    monkeypatch.setattr(p._qp, "solve",
                        lambda *args, **kw: StepSolution(np.zeros(22), False, "failed", 0))
    prev = np.zeros(22)
    out, changed = p.project(_crossed(), prev)
    assert changed and p.qp_failures == 1 and p.fallbacks == 1
    np.testing.assert_array_equal(out, prev)
    lo, hi = wave22.joint_limits()
    layer = SafetyLayer(wave22.joint_names(), lo, hi, np.clip(np.zeros(22), lo, hi),
                        SafetyConfig(max_velocity_rad_s=100.0, max_acceleration_rad_s2=1e5),
                        WatchdogConfig(), p)
    for k in range(5):
        layer.watchdog.feed(k * 20_000_000)
        layer.step(_crossed(), k * 20_000_000, 0.02)
        assert not _colliding(p, layer.command_rad)
    assert layer.counters.collision_qp_failures == p.qp_failures > 1
    assert layer.counters.collision_fallbacks >= p.fallbacks > 1
