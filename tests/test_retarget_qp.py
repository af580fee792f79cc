"""The step-QP back-ends: the same problem gives the same solution, and a problem without one
is reported with the solver's status, never as a step."""

from __future__ import annotations

import numpy as np
import pytest

from dexemg_cli.errors import DexemgError
from dexemg_cli.retarget.qp import (
    DaqpBackend,
    OsqpBackend,
    Rows,
    StepSolution,
    make_backend,
    qp_solver_names,
)

N = 6


def _problem(seed: int) -> tuple:
    """A strictly convex step QP with a box, two soft rows and one hard two-sided row."""
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(9, N))
    H = 2.0 * (J.T @ J + 0.1 * np.eye(N))
    c = rng.normal(size=N) * 5.0
    lower, upper = -rng.uniform(0.2, 1.0, N), rng.uniform(0.2, 1.0, N)
    soft = Rows(rng.normal(size=(2, N)), rng.uniform(0.1, 0.5, 2), np.full(2, np.inf))
    hard = Rows(rng.normal(size=(1, N)), np.array([-0.2]), np.array([0.3]))
    return H, c, lower, upper, hard, soft


def _check_kkt_feasible(dq: np.ndarray, lower, upper, hard: Rows) -> None:
    assert np.all(dq >= lower - 1e-5) and np.all(dq <= upper + 1e-5)
    a = hard.A @ dq
    assert np.all(a >= hard.lower - 1e-5) and np.all(a <= hard.upper + 1e-5)


@pytest.mark.parametrize("name", [n for n in qp_solver_names() if n != "osqp"])
@pytest.mark.parametrize("seed", range(5))
def test_every_installed_backend_agrees_with_osqp(name: str, seed: int) -> None:
    H, c, lower, upper, hard, soft = _problem(seed)
    ref = OsqpBackend(N, (2,), eps=1e-9, max_iter=100_000).solve(H, c, lower, upper, hard, soft,
                                                                  10.0)
    got = make_backend(name, N).solve(H, c, lower, upper, hard, soft, 10.0)
    assert ref.ok and got.ok, (ref.status, got.status)
    _check_kkt_feasible(got.dq, lower, upper, hard)
    # each back-end runs at its own default tolerance; proxqp's (a residual of 1e-3, like the
    # OSQP default here) is the loosest: steps agree to 1e-2 rad, the others to 1e-4
    np.testing.assert_allclose(got.dq, ref.dq, atol=1e-2 if name == "proxqp" else 1e-4)


def test_the_bench_needs_at_least_one_qpsolvers_backend_here() -> None:
    """The equivalence above must not pass by being empty where the dev extra is installed."""
    pytest.importorskip("daqp")
    assert "daqp" in qp_solver_names()


def test_daqp_is_called_directly_and_its_buffers_carry_nothing_between_row_counts() -> None:
    """The default back-end reuses one set of arrays per row count: a solve with other rows in
    between gives bitwise the answer of a fresh back-end."""
    H, c, lower, upper, hard, soft = _problem(4)
    assert isinstance(make_backend("daqp", N), DaqpBackend)
    fresh = DaqpBackend(N).solve(H, c, lower, upper, hard, soft, 10.0)
    backend = DaqpBackend(N)
    one = Rows(soft.A[:1], soft.lower[:1], soft.upper[:1])
    for h, s in ((None, None), (hard, one), (None, soft), (hard, soft)):
        assert backend.solve(H, c, lower, upper, h, s, 10.0).ok
    again = backend.solve(H, c, lower, upper, hard, soft, 10.0)
    np.testing.assert_array_equal(again.dq, fresh.dq)
    flipped = Rows(np.eye(N)[:1], np.array([0.5]), np.array([-0.5]))
    r = backend.solve(H, c, lower, upper, flipped, None, 1.0)
    assert not r.ok and "lower > upper" in r.status


def test_daqp_reports_contradictory_rows_as_infeasible_and_recovers() -> None:
    H, c, lower, upper, _, soft = _problem(1)
    backend = DaqpBackend(N)
    row = np.zeros((2, N))
    row[:, 0] = 1.0
    contradiction = Rows(row, np.array([0.1, -np.inf]), np.array([np.inf, -0.1]))
    bad = backend.solve(H, c, lower, upper, contradiction, soft, 10.0)
    assert not bad.ok and bad.status == "primal_infeasible"
    good = backend.solve(H, c, lower, upper, None, soft, 10.0)
    assert good.ok and good.status == "solved"


def test_contradictory_rows_are_primal_infeasible_and_the_next_solve_recovers() -> None:
    H, c, lower, upper, _, soft = _problem(1)
    backend = OsqpBackend(N, (2,))
    row = np.zeros((2, N))
    row[:, 0] = 1.0
    contradiction = Rows(row, np.array([0.1, -np.inf]), np.array([np.inf, -0.1]))
    bad = backend.solve(H, c, lower, upper, contradiction, soft, 10.0)
    assert not bad.ok and bad.status == "primal_infeasible"
    np.testing.assert_array_equal(bad.dq, 0.0)
    good = backend.solve(H, c, lower, upper, None, soft, 10.0)
    assert good.ok and good.status == "solved"


def test_rows_with_lower_above_upper_fail_without_a_stale_answer(capfd) -> None:
    H, c, lower, upper, _, _ = _problem(2)
    backend = OsqpBackend(N)
    assert backend.solve(H, c, lower, upper, None, None, 1.0).ok
    flipped = Rows(np.eye(N)[:1], np.array([0.5]), np.array([-0.5]))
    r = backend.solve(H, c, lower, upper, flipped, None, 1.0)
    assert not r.ok and "lower > upper" in r.status
    assert "ERROR" not in capfd.readouterr().err


@pytest.mark.parametrize("bad", [np.inf, np.nan])
def test_non_finite_data_is_refused_and_does_not_poison_the_warm_start(bad: float) -> None:
    H, c, lower, upper, _, soft = _problem(3)
    backend = OsqpBackend(N, (2,))
    before = backend.solve(H, c, lower, upper, None, soft, 10.0)
    c_bad = c.copy()
    c_bad[2] = bad
    r = backend.solve(H, c_bad, lower, upper, None, soft, 10.0)
    assert not r.ok and "non-finite" in r.status
    after = backend.solve(H, c, lower, upper, None, soft, 10.0)
    assert after.ok
    np.testing.assert_allclose(after.dq, before.dq, atol=1e-3)


def test_a_non_convex_cost_from_a_broken_term_fails_and_the_structure_is_rebuilt() -> None:
    H, c, lower, upper, _, _ = _problem(4)
    backend = OsqpBackend(N)
    H_bad = H.copy()
    H_bad[0, 1] = H_bad[1, 0] = np.nan
    assert not backend.solve(H_bad, c, lower, upper, None, None, 1.0).ok
    assert backend.solve(H, c, lower, upper, None, None, 1.0).ok


def test_an_iteration_limit_is_a_failure() -> None:
    H, c, lower, upper, hard, soft = _problem(0)
    r = OsqpBackend(N, (2,), max_iter=1).solve(H, c, lower, upper, hard, soft, 10.0)
    assert not r.ok and r.status == "max_iter_reached" and r.iterations == 1


def test_unknown_backend_lists_the_installed_ones() -> None:
    with pytest.raises(DexemgError) as e:
        make_backend("gurobi-nope", N)
    assert "'gurobi-nope' is not available; installed: osqp" in str(e.value)
    for name in qp_solver_names():
        assert name in str(e.value)


class _LeastSquaresBackend:
    """A back-end written against the QPBackend protocol alone: box-constrained QPs through
    scipy's bounded least squares (½xᵀHx + cᵀx = ½‖Lᵀx + L⁻¹c‖² + const with H = LLᵀ); it
    declines rows, which the collision-free test config never asks for."""

    name = "scipy-lsq"

    def solve(self, H, c, lower, upper, hard, soft, slack_weight):
        from scipy.optimize import lsq_linear

        n = len(c)
        if (hard is not None and hard.count) or (soft is not None and soft.count):
            return StepSolution(np.zeros(n), False, "rows unsupported", 0)
        L = np.linalg.cholesky(H)
        res = lsq_linear(L.T, -np.linalg.solve(L, c), bounds=(lower, upper), tol=1e-12)
        return StepSolution(res.x, bool(res.success), "solved" if res.success else "failed",
                            int(res.nit))

    def reset(self) -> None:
        """Solved cold every step: nothing carried over."""


def test_a_backend_written_against_the_protocol_drives_the_retargeter() -> None:
    from dataclasses import replace

    from dexemg_cli.retarget.config import load_config
    from dexemg_cli.retarget.solver import Retargeter

    cfg = load_config("wave22-manus-25")
    cfg = replace(cfg, collision=replace(cfg.collision, enabled=False),
                  solver=replace(cfg.solver, osqp_eps=1e-7, osqp_max_iter=100_000))
    ours = Retargeter(cfg, use_cache=False)
    theirs = Retargeter(cfg, robot=ours.robot, use_cache=False, qp_solver=_LeastSquaresBackend())
    assert theirs.qp.name == "scipy-lsq"
    rng = np.random.default_rng(11)
    q_to = rng.uniform(ours.robot.lower_rad, ours.robot.upper_rad) * 0.5
    for s in np.linspace(0.0, 1.0, 20):
        targets = ours.robot.frame_positions(s * q_to, ours.frames)
        a, b = ours.solve_targets(targets, 1 / 90), theirs.solve_targets(targets, 1 / 90)
        assert not b.qp_failed
        np.testing.assert_allclose(b.q_rad, a.q_rad, atol=1e-4)
