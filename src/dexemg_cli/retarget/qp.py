"""The per-step QP on x = [Δq, s] and the back-ends that solve it.

    min  ½ΔqᵀHΔq + cᵀΔq + w‖s‖²
    s.t. lower ≤ Δq ≤ upper                      (the intersected boxes)
         hard.lower ≤ A_h Δq ≤ hard.upper          (rows that must hold)
         A_s Δq + s ≥ soft.lower,  s ≥ 0           (rows kept feasible by a penalised slack)

Units are the QP's own (mm, rad): see `terms`. Two kinds of back-end, one interface:

- `OsqpBackend` (the default): one OSQP problem per row capacity, built once with a fixed
  sparsity pattern; each step only updates values and re-solves warm from the last solution.
- `QpsolversBackend`: any other solver qpsolvers finds installed (daqp, proxqp, clarabel, piqp,
  ...), given the same problem densely at every step (no warm start).

A step whose solver does not report a solution (infeasible, iteration limit, non-finite data)
comes back with `ok = False` and its status; it is never turned into a zero step here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import osqp
import scipy.sparse as sp

from dexemg_cli.errors import DexemgError

DEFAULT_QP_SOLVER = "osqp"
OSQP_INF = 1e30  # OSQP's own infinity; bounds beyond it are "no bound"
_OSQP_OK = {int(osqp.SolverStatus.OSQP_SOLVED), int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE)}
_OSQP_STATUS = {int(s): s.name.removeprefix("OSQP_").lower() for s in osqp.SolverStatus}
_DAQP_OK = {1, 2}  # optimal; optimal with soft constraints relaxed (none are declared here)
_DAQP_STATUS = {-1: "primal_infeasible", -2: "cycling", -3: "unbounded",
                -4: "maximum_iterations_reached", -5: "nonconvex", -6: "overdetermined_start"}


@dataclass(frozen=True)
class Rows:
    """lower ≤ A Δq ≤ upper: A (k, nv), lower and upper (k,), ±inf for no bound."""

    A: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    @property
    def count(self) -> int:
        return len(self.lower)


@dataclass(frozen=True)
class StepSolution:
    """One QP solve: the step (nv,), whether the solver found it, its status and iterations.
    Without a solution (`ok` False) `dq` is zeros and means nothing: callers check `ok`."""

    dq: np.ndarray
    ok: bool
    status: str
    iterations: int


class QPBackend(Protocol):
    """Solves the step QP above; `name` is what the config and the CLI call it."""

    name: str

    def solve(self, H: np.ndarray, c: np.ndarray, lower: np.ndarray, upper: np.ndarray,
              hard: Rows | None, soft: Rows | None, slack_weight: float) -> StepSolution: ...

    def reset(self) -> None:
        """Forget any state carried from solve to solve (a warm start), so that after a
        retargeter's reset the next solves are those of a new back-end."""
        ...


def _failed(n: int, status: str, iterations: int = 0) -> StepSolution:
    return StepSolution(np.zeros(n), False, status, iterations)


def _pack_box(lower: np.ndarray, upper: np.ndarray, lo_out: np.ndarray,
              up_out: np.ndarray) -> None:
    """The Δq box into the solver's bound vectors, ±inf → ±OSQP_INF (the ufuncs: np.clip costs
    several times more at this size)."""
    np.maximum(lower, -OSQP_INF, out=lo_out)
    np.minimum(upper, OSQP_INF, out=up_out)


def _pack_hard(hard: Rows, lo_out: np.ndarray, up_out: np.ndarray) -> bool:
    """The hard rows' bounds into the solver's bound vectors, clipped to ±OSQP_INF; False when
    some row has lower > upper or a NaN bound (no solver is then called)."""
    np.clip(hard.lower, -OSQP_INF, OSQP_INF, out=lo_out)
    np.clip(hard.upper, -OSQP_INF, OSQP_INF, out=up_out)
    return bool(np.all(lo_out <= up_out))


def _finite_data(H: np.ndarray, c: np.ndarray) -> bool:
    """Non-finite targets reach the QP as a non-finite c; one dot product says so (a NaN in H
    alone, from a broken term, makes OSQP fail its factorisation, which is reported too)."""
    return math.isfinite(float(c @ c))


class _OsqpStructure:
    """OSQP problem with a fixed sparsity pattern: n joint steps, r hard rows, m soft rows.

    Constraint rows of A: the identity on Δq (box), the identity on the slacks (s ≥ 0), the m
    soft rows [A_s, I], then the r hard rows [A_h, 0].
    """

    # OSQP 1.x also stops only once the duality gap is within eps; on the repair QPs (up to 36
    # clearance rows) that kept ADMM running to max_iter, a failed QP, where the primal and dual
    # residuals (OSQP's classic criteria, still eps) had long converged. Measured on the step
    # QPs of a glove session (benchmarks/retarget/osqp_settings.py): 0.88x the time per solve,
    # 23 -> 1 of 5 861 QPs at the iteration limit, joints 1.2e-4 rad (median) from the exact
    # optimum against 5e-5.
    check_dualgap = False

    def __init__(self, n: int, r: int, m: int, eps: float, max_iter: int,
                 scaling: int = 2) -> None:
        self.n, self.r, self.m = n, r, m
        nx = n + m
        # P: full upper triangle of the Δq block, diagonal for the slacks (CSC, column order).
        rows, cols = [], []
        for j in range(n):
            rows += list(range(j + 1))
            cols += [j] * (j + 1)
        for k in range(m):
            rows.append(n + k)
            cols.append(n + k)
        self.p_rows = np.array(rows[: n * (n + 1) // 2])
        self.p_cols = np.array(cols[: n * (n + 1) // 2])
        P = sp.csc_matrix((np.ones(len(rows)), (rows, cols)), shape=(nx, nx))
        n_con = n + 2 * m + r
        a_rows, a_cols = [], []
        for j in range(n):
            a_rows += [j] + [n + m + k for k in range(m)] + [n + 2 * m + h for h in range(r)]
            a_cols += [j] * (1 + m + r)
        for k in range(m):
            a_rows += [n + k, n + m + k]
            a_cols += [n + k, n + k]
        A = sp.csc_matrix((np.ones(len(a_rows)), (a_rows, a_cols)), shape=(n_con, nx))
        assert A.has_sorted_indices and A.nnz == len(a_rows)
        self.Ax = np.ones(A.nnz)
        # view per Δq column: [1, soft a_0j … a_(m-1)j, hard a_0j … a_(r-1)j]
        self._Ax_block = self.Ax[: n * (1 + m + r)].reshape(n, 1 + m + r)
        self.l = np.zeros(n_con)
        self.u = np.zeros(n_con)
        # constant parts, written once: s ≥ 0, soft rows without an upper bound, and no linear
        # cost on the slacks (a linear term makes ADMM converge ~10x slower here)
        self.u[n : n + 2 * m] = OSQP_INF
        self.qv = np.zeros(nx)
        self.Px = np.ones(P.nnz)
        self.solver = osqp.OSQP()
        # Two Ruiz passes: the QP is already in balanced units (mm, rad), and each pass is paid
        # again at every matrix update (10 passes cost ~3x the solve itself).
        self.solver.setup(
            P, self.qv, A, -np.ones(n_con), np.ones(n_con),
            verbose=False, eps_abs=eps, eps_rel=eps, polishing=False, warm_starting=True,
            max_iter=max_iter, check_termination=5, adaptive_rho=True, scaling=scaling,
            check_dualgap=self.check_dualgap,
        )
        # The wrapper's update()/solve() re-validate and build a result namespace on every
        # call (~25 µs of a ~60 µs solve); use the extension object directly when it exists.
        self._raw = getattr(self.solver, "_solver", None)

    def solve(self, H: np.ndarray, c: np.ndarray, lower: np.ndarray, upper: np.ndarray,
              hard: Rows | None, soft: Rows | None, slack_weight: float) -> StepSolution:
        n, m, r = self.n, self.m, self.r
        self.Px[: len(self.p_rows)] = H[self.p_rows, self.p_cols]
        self.Px[len(self.p_rows):] = 2.0 * slack_weight
        self.qv[:n] = c
        _pack_box(lower, upper, self.l[:n], self.u[:n])  # ±inf → OSQP's ±1e30
        if m:
            k = 0 if soft is None else soft.count
            block = self._Ax_block[:, 1 : 1 + m]
            lo_s = self.l[n + m : n + 2 * m]
            if k < m:  # unused rows have no bound, so their slack sits at zero by its own cost
                lo_s[k:] = -OSQP_INF
                block[:, k:] = 0.0
            if soft is not None and k:
                block[:, :k] = soft.A.T
                np.maximum(soft.lower, -OSQP_INF, out=lo_s[:k])
        if r:
            k = 0 if hard is None else hard.count
            block = self._Ax_block[:, 1 + m :]
            lo_h, up_h = self.l[n + 2 * m :], self.u[n + 2 * m :]
            lo_h[:] = -OSQP_INF
            up_h[:] = OSQP_INF
            block[:, k:] = 0.0
            if hard is not None and k:
                block[:, :k] = hard.A.T
                # OSQP refuses an update with lower > upper and would then re-solve the previous
                # problem and report its status (the return codes below say so too; this check
                # keeps its message off stderr). The solver keeps its own boxes consistent.
                if not _pack_hard(hard, lo_h[:k], up_h[:k]):
                    return _failed(n, "rows with lower > upper or NaN bounds")
        raw = self._raw
        if raw is not None:
            if (raw.update_data_vec(q=self.qv, l=self.l, u=self.u)
                    or raw.update_data_mat(P_x=self.Px, P_i=None, A_x=self.Ax, A_i=None)):
                return _failed(n, "invalid problem data")
            raw.solve()
            x, info = raw.solution.x, raw.info
        else:
            try:
                self.solver.update(q=self.qv, l=self.l, u=self.u, Px=self.Px, Ax=self.Ax)
            except (ValueError, osqp.OSQPException):
                return _failed(n, "invalid problem data")
            res = self.solver.solve(raise_error=False)
            x, info = res.x, res.info
        status = int(info.status_val)
        if status not in _OSQP_OK:
            return _failed(n, _OSQP_STATUS.get(status, f"status {status}"), int(info.iter))
        if x is None or not np.all(np.isfinite(x[:n])):
            return _failed(n, "non-finite solution", int(info.iter))
        return StepSolution(np.array(x[:n]), True, "solved", int(info.iter))


class OsqpBackend:
    """Warm-started OSQP: one fixed-structure problem per (hard rows, soft rows) capacity.

    Soft rows use the smallest prepared capacity that holds them (the KKT refactorisation cost
    grows with every row kept in the structure); hard-row capacities are built on first use.
    """

    name = DEFAULT_QP_SOLVER

    def __init__(self, nv: int, soft_capacities: tuple[int, ...] = (0,), eps: float = 1e-3,
                 max_iter: int = 1000) -> None:
        self.nv, self.eps, self.max_iter = nv, eps, max_iter
        caps = sorted(set(soft_capacities) | {0})
        # smallest prepared capacity for each row count, by index
        self._cap_for = [next(c for c in caps if c >= k) for k in range(caps[-1] + 1)]
        self._problems: dict[tuple[int, int], _OsqpStructure] = {}
        self._used = False  # solved since construction or the last reset
        for m in caps:
            self._problem(0, m)

    def _problem(self, r: int, m: int) -> _OsqpStructure:
        key = (r, m)
        if key not in self._problems:
            self._problems[key] = _OsqpStructure(self.nv, r, m, self.eps, self.max_iter)
        return self._problems[key]

    def reset(self) -> None:
        """Forget every warm start (iterates, duals and adapted rho): after a reset the next
        solves are those of a new backend, so a retargeter reused across trials gives each
        trial the result a fresh one would (structures are rebuilt on first use)."""
        if self._used:
            self._problems.clear()
            self._used = False

    def _discard(self, r: int, m: int) -> None:
        """Forget a structure after a failed solve: its warm start (and after invalid data, its
        factorisation) would poison every later solve; it is rebuilt on next use."""
        self._problems.pop((r, m), None)

    def solve(self, H: np.ndarray, c: np.ndarray, lower: np.ndarray, upper: np.ndarray,
              hard: Rows | None, soft: Rows | None, slack_weight: float) -> StepSolution:
        if not _finite_data(H, c):
            return _failed(self.nv, "non-finite problem data")
        k = 0 if soft is None else soft.count
        m = self._cap_for[k] if k < len(self._cap_for) else k
        r = 0 if hard is None else hard.count
        self._used = True
        sol = self._problem(r, m).solve(H, c, lower, upper, hard, soft, slack_weight)
        if not sol.ok:
            self._discard(r, m)
        return sol


class DaqpBackend:
    """DAQP (dual active set, dense) called directly on preallocated arrays, one set per
    (soft rows, hard rows) count.

    Why: the step QP has 22 joints and at most a few dozen rows; an active-set solve finds its
    exact optimum in ~10 µs, where warm ADMM needs tens of iterations to reach its tolerance
    and qpsolvers' generic path rebuilds the problem around the call. The slacks are explicit
    variables, as for OSQP, so both back-ends solve the same problem.
    """

    name = "daqp"

    def __init__(self, nv: int) -> None:
        import daqp

        self.nv = nv
        self._solve = daqp.solve
        self._buffers: dict[tuple[int, int], tuple[np.ndarray, ...]] = {}

    def reset(self) -> None:
        """Nothing to forget: every step is solved cold (the buffers carry no state)."""

    def _arrays(self, k: int, r: int) -> tuple[np.ndarray, ...]:
        key = (k, r)
        if key not in self._buffers:
            n = self.nv
            nx = n + k
            P = np.zeros((nx, nx))
            f = np.zeros(nx)
            A = np.zeros((k + r, nx))
            A[:k, n:] = np.eye(k)  # soft row i: A_s Δq + s_i ≥ lower_i
            bu = np.full(nx + k + r, OSQP_INF)
            bl = np.full(nx + k + r, -OSQP_INF)
            bl[n:nx] = 0.0  # s ≥ 0
            self._buffers[key] = (P, f, A, bu, bl)
        return self._buffers[key]

    def solve(self, H: np.ndarray, c: np.ndarray, lower: np.ndarray, upper: np.ndarray,
              hard: Rows | None, soft: Rows | None, slack_weight: float) -> StepSolution:
        n = self.nv
        if not _finite_data(H, c):
            return _failed(n, "non-finite problem data")
        k = 0 if soft is None else soft.count
        r = 0 if hard is None else hard.count
        P, f, A, bu, bl = self._arrays(k, r)
        nx = n + k
        P[:n, :n] = H
        if k:
            assert soft is not None  # k > 0
            P[range(n, nx), range(n, nx)] = 2.0 * slack_weight
            A[:k, :n] = soft.A
            np.maximum(soft.lower, -OSQP_INF, out=bl[nx : nx + k])
        f[:n] = c
        _pack_box(lower, upper, bl[:n], bu[:n])
        if r:
            assert hard is not None  # r > 0
            A[k:, :n] = hard.A
            if not _pack_hard(hard, bl[nx + k :], bu[nx + k :]):
                return _failed(n, "rows with lower > upper or NaN bounds")
        x, _, flag, info = self._solve(P, f, A, bu, bl)
        iterations = int(info.get("iterations", 0)) if isinstance(info, dict) else 0
        if flag not in _DAQP_OK:
            return _failed(n, _DAQP_STATUS.get(flag, f"daqp exit flag {flag}"), iterations)
        dq = np.array(x[:n])
        if not np.all(np.isfinite(dq)):
            return _failed(n, "non-finite solution", iterations)
        return StepSolution(dq, True, "solved", iterations)


class QpsolversBackend:
    """Any QP solver qpsolvers has installed, given the whole problem densely at every step."""

    def __init__(self, name: str, nv: int) -> None:
        import qpsolvers

        self.name = name
        self.nv = nv
        self._qpsolvers = qpsolvers
        # dense solvers get numpy arrays; sparse-only ones (clarabel) scipy CSC matrices
        self._dense = name in qpsolvers.dense_solvers

    def reset(self) -> None:
        """Nothing to forget: each step is a new dense problem, solved cold."""

    def solve(self, H: np.ndarray, c: np.ndarray, lower: np.ndarray, upper: np.ndarray,
              hard: Rows | None, soft: Rows | None, slack_weight: float) -> StepSolution:
        n = self.nv
        if not _finite_data(H, c):
            return _failed(n, "non-finite problem data")
        k = 0 if soft is None else soft.count
        nx = n + k
        P = np.zeros((nx, nx))
        P[:n, :n] = 0.5 * (H + H.T)
        P[n:, n:] = 2.0 * slack_weight * np.eye(k)
        q = np.zeros(nx)
        q[:n] = c
        # Slacks unbounded above: a finite cap (even a kilometre in mm) stalls the interior-point
        # solvers (clarabel "AlmostSolved") on contact frames.
        lb = np.concatenate([lower, np.zeros(k)])
        ub = np.concatenate([upper, np.full(k, np.inf)])
        G_parts, h_parts = [], []
        if hard is not None and hard.count:
            up, lo = np.isfinite(hard.upper), np.isfinite(hard.lower)
            G_parts += [np.hstack([hard.A[up], np.zeros((up.sum(), k))]),
                        np.hstack([-hard.A[lo], np.zeros((lo.sum(), k))])]
            h_parts += [hard.upper[up], -hard.lower[lo]]
        if soft is not None and k:
            G_parts.append(-np.hstack([soft.A, np.eye(k)]))  # A_s Δq + s ≥ lower
            h_parts.append(-soft.lower)
        G = np.vstack(G_parts) if G_parts else None
        h = np.concatenate(h_parts) if h_parts else None
        if not self._dense:
            P = sp.csc_matrix(P)
            G = None if G is None else sp.csc_matrix(G)
        problem = self._qpsolvers.Problem(P, q, G, h, None, None, lb, ub)
        try:
            sol = self._qpsolvers.solve_problem(problem, solver=self.name)
        except ValueError as e:  # the solver rejected the data (e.g. not positive definite)
            return _failed(n, f"{self.name}: {e}")
        if not sol.found or sol.x is None or not np.all(np.isfinite(sol.x[:n])):
            return _failed(n, f"{self.name}: no solution found")
        return StepSolution(np.array(sol.x[:n]), True, "solved", 0)


def _has(module: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module) is not None


def qp_solver_names() -> tuple[str, ...]:
    """`osqp` (warm started, the default) and every other solver qpsolvers finds installed."""
    import qpsolvers

    return (DEFAULT_QP_SOLVER, *sorted(s for s in qpsolvers.available_solvers
                                       if s != DEFAULT_QP_SOLVER))


def make_backend(name: str, nv: int, soft_capacities: tuple[int, ...] = (0,), eps: float = 1e-3,
                 max_iter: int = 1000) -> QPBackend:
    """The back-end called `name`; an unknown or uninstalled one lists those available."""
    if name == DEFAULT_QP_SOLVER:
        return OsqpBackend(nv, soft_capacities, eps, max_iter)
    if name == DaqpBackend.name and _has("daqp"):
        return DaqpBackend(nv)
    names = qp_solver_names()
    if name not in names:
        raise DexemgError(
            f"QP solver {name!r} is not available; installed: {', '.join(names)} "
            "(any other solver qpsolvers supports works once pip-installed)"
        )
    return QpsolversBackend(name, nv)
