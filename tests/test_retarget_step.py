"""One differential-IK step shared by the retargeter and the teleop projector: `assemble` sums
the terms and intersects the constraints as written out by hand, and the projector's steps
through it are bitwise those of the hand-written loop it replaced."""

from __future__ import annotations

import numpy as np
import pytest

from dexemg_cli.hands import wave22
from dexemg_cli.hands.robot import load_robot
from dexemg_cli.retarget.constraints import Box, JointLimits, TrustRegion, VelocityBound
from dexemg_cli.retarget.kinematics import Kinematics
from dexemg_cli.retarget.qp import Rows, make_backend
from dexemg_cli.retarget.step import StepProblem, assemble, solve_step
from dexemg_cli.retarget.terms import Objective, StepDampingTerm
from dexemg_cli.teleop.projector import _SLACK_WEIGHT, SafetyProjector


class _Quadratic:
    """A fixed random PSD objective (a term any caller could write)."""

    def __init__(self, rng: np.random.Generator, n: int) -> None:
        J = rng.normal(size=(n + 3, n))
        self.objective = Objective(J.T @ J, rng.normal(size=n))

    def qp_objective(self, kin: Kinematics, q: np.ndarray) -> Objective:
        return self.objective


class _Row:
    def __init__(self, rows: Rows) -> None:
        self.rows = rows

    def qp_constraint(self, kin: Kinematics, q: np.ndarray) -> Rows:
        return self.rows


class _Nothing:
    def qp_objective(self, kin: Kinematics, q: np.ndarray) -> None:
        return None

    def qp_constraint(self, kin: Kinematics, q: np.ndarray) -> None:
        return None


@pytest.fixture(scope="module")
def kin() -> Kinematics:
    return Kinematics(load_robot("wave22", "right"))


def test_assemble_sums_terms_intersects_boxes_and_stacks_rows(kin: Kinematics) -> None:
    rng = np.random.default_rng(5)
    n = kin.nv
    robot = kin.robot
    q = robot.to_pin(rng.uniform(robot.lower_rad, robot.upper_rad))
    a, b = _Quadratic(rng, n), _Quadratic(rng, n)
    limits = JointLimits(robot.model.lowerPositionLimit, robot.model.upperPositionLimit)
    velocity = VelocityBound(30.0)
    velocity.q_prev, velocity.dt_s = q + rng.normal(0.0, 0.05, n), 1 / 90
    r1 = Rows(rng.normal(size=(2, n)), -np.ones(2), np.ones(2))
    r2 = Rows(rng.normal(size=(1, n)), np.array([-np.inf]), np.array([0.5]))
    problem = StepProblem((a, _Nothing(), b, StepDampingTerm(3.0)),
                          (limits, _Row(r1), velocity, _Nothing(), TrustRegion(0.2), _Row(r2)))
    step = assemble(problem, kin, q)
    np.testing.assert_array_equal(step.H, a.objective.H + b.objective.H + 6.0 * np.eye(n))
    np.testing.assert_array_equal(step.c, a.objective.c + b.objective.c)
    vlo, vhi = velocity.bounds(q)
    lo = np.maximum(np.maximum(robot.model.lowerPositionLimit - q, vlo), -0.2)
    hi = np.maximum(np.minimum(np.minimum(robot.model.upperPositionLimit - q, vhi), 0.2), lo)
    np.testing.assert_array_equal(step.lower, lo)
    np.testing.assert_array_equal(step.upper, hi)
    np.testing.assert_array_equal(step.hard.A, np.vstack([r1.A, r2.A]))
    np.testing.assert_array_equal(step.hard.upper, np.concatenate([r1.upper, r2.upper]))
    # no constraint: an unbounded box and no rows; buffers passed in are the ones filled
    H, c = np.full((n, n), 7.0), np.full(n, 7.0)
    free = assemble(StepProblem((a,), ()), kin, q, H, c)
    assert free.H is H and free.c is c and free.hard is None
    assert np.all(np.isinf(free.lower)) and np.all(np.isinf(free.upper))
    np.testing.assert_array_equal(free.H, 0.0 + a.objective.H)
    sol, dq = solve_step(step, make_backend("daqp", n))
    assert sol.ok and np.all(dq >= step.lower) and np.all(dq <= step.upper)


def test_a_constraint_of_another_type_is_refused(kin: Kinematics) -> None:
    class Odd:
        def qp_constraint(self, kin: Kinematics, q: np.ndarray) -> Box | Rows | None:
            return 3.0  # type: ignore[return-value]

    with pytest.raises(TypeError, match="Odd.qp_constraint returned float"):
        assemble(StepProblem((), (Odd(),)), kin, np.zeros(kin.nv))


def _reference_project(p: SafetyProjector, target: np.ndarray) -> np.ndarray:
    """The projector's QP loop written out: H = 2I, c = 2(q − q_target), the joint-limit box
    cut by the trust region, the clearance rows as soft rows."""
    q_t = p.robot.to_pin(p.robot.couple(np.clip(target, p.robot.lower_rad, p.robot.upper_rad)))
    q = q_t.copy()
    H = 2.0 * np.eye(p.kin.nv)
    for _ in range(p.iterations):
        p.kin.update(q)
        lo, hi = p.limits.bounds(q)
        tr = p.trust.bounds(q)
        lo, hi = np.maximum(lo, tr[0]), np.minimum(hi, tr[1])
        soft = p.rows.qp_constraint(p.kin, q)
        sol = p._qp.solve(H, 2.0 * (q - q_t), lo, hi, None, soft, _SLACK_WEIGHT)
        assert sol.ok
        q = np.clip(q + np.clip(sol.dq, lo, hi), p.limits.lower, p.limits.upper)
        if soft is None or np.max(np.abs(sol.dq)) < 1e-4:
            break
    return p.robot.from_pin(q)


def test_the_projector_through_solve_step_equals_the_written_out_loop() -> None:
    """Two projectors given the same commands in the same order (the collision model carries
    contact candidates from call to call, so each needs its own)."""
    p, ref = SafetyProjector("wave22", "right"), SafetyProjector("wave22", "right")
    names = wave22.joint_names("right")
    rng = np.random.default_rng(2)
    projected = 0
    for _ in range(12):
        q = np.zeros(22)
        spread = rng.uniform(0.2, 0.35)
        q[names.index("right_index_MCP_AA")] = spread
        q[names.index("right_middle_MCP_AA")] = -spread
        q += rng.normal(0.0, 0.05, 22)
        if ref.distance_m(q) >= 0:
            continue
        out, changed = p.project(q, np.zeros(22))
        assert changed and p.distance_m(out) >= 0
        np.testing.assert_array_equal(out, _reference_project(ref, q))
        projected += 1
    assert projected >= 6
