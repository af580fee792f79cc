"""The step QP of a hand with mimic joints, solved in its free joints only.

Why a reduced parametrisation and not equality rows: with Δq = S Δz (S: one column per free
joint, the mimic joint's row carrying its multiplier), every step the QP returns keeps
q_mimic = a·q_parent + b to rounding (1e-15 rad), whatever the back-end's tolerance. An
equality row would hold only to OSQP's ε (1e-3 in the QP's units) and the per-joint clipping
after the solve would break it further. The problem also gets smaller (n − mimic variables).

`CoupledBackend` wraps any `qp.QPBackend` built for the free joints: every objective term,
box and row stays written in full Δq (pinocchio order), and is mapped here —
H → SᵀHS, c → Sᵀc, rows A → AS, and a mimic joint's box lo ≤ a·Δz ≤ hi onto its parent's.
The step's start pose must be coupled (the solver couples its start and reset poses).
"""

from __future__ import annotations

import numpy as np

from dexemg_cli.hands.coupling import coupler
from dexemg_cli.hands.robot import Robot
from dexemg_cli.retarget.qp import QPBackend, Rows, StepSolution


def free_size(robot: Robot) -> int:
    """Number of QP variables for `robot`: its free (non-mimic) joints."""
    return coupler(robot).n_free if robot.couplings else robot.model.nv


class CoupledBackend:
    """A `QPBackend` on Δq (pinocchio order) that solves in the free joints through `inner`."""

    def __init__(self, inner: QPBackend, robot: Robot) -> None:
        c = coupler(robot)
        self.inner = inner
        self.name = inner.name
        self.S, _ = c.basis(robot.pin_index)
        self.St = np.ascontiguousarray(self.S.T)
        pin = np.asarray(robot.pin_index)
        col = {int(j): k for k, j in enumerate(c.free)}
        self._free_rows = pin[c.free]  # Δq row of each Δz column's own joint
        self._mimic_rows = pin[c.mimic]
        self._mimic_cols = np.array([col[int(r)] for r in c.root], dtype=np.int64)
        self._a = c.multiplier.copy()
        self._pos = self._a > 0
        self._neg = self._a < 0
        nz = c.n_free
        self._lo = np.empty(nz)
        self._hi = np.empty(nz)

    def reset(self) -> None:
        """Forget the inner backend's warm start (see `OsqpBackend.reset`)."""
        self.inner.reset()

    def _rows(self, rows: Rows | None) -> Rows | None:
        if rows is None:
            return None
        return Rows(rows.A @ self.S, rows.lower, rows.upper)

    def solve(self, H: np.ndarray, c: np.ndarray, lower: np.ndarray, upper: np.ndarray,
              hard: Rows | None, soft: Rows | None, slack_weight: float) -> StepSolution:
        St = self.St
        Hz = St @ H @ self.S
        cz = St @ c
        lo, hi = self._lo, self._hi
        lo[:] = lower[self._free_rows]
        hi[:] = upper[self._free_rows]
        a = self._a
        with np.errstate(divide="ignore", invalid="ignore"):
            m_lo = np.where(self._pos, lower[self._mimic_rows] / a,
                            np.where(self._neg, upper[self._mimic_rows] / a, -np.inf))
            m_hi = np.where(self._pos, upper[self._mimic_rows] / a,
                            np.where(self._neg, lower[self._mimic_rows] / a, np.inf))
        np.maximum.at(lo, self._mimic_cols, m_lo)
        np.minimum.at(hi, self._mimic_cols, m_hi)
        np.maximum(hi, lo, out=hi)
        sol = self.inner.solve(Hz, cz, lo, hi, self._rows(hard), self._rows(soft), slack_weight)
        if not sol.ok:
            return StepSolution(np.zeros(len(c)), False, sol.status, sol.iterations)
        dz = np.minimum(np.maximum(sol.dq, lo), hi)
        return StepSolution(self.S @ dz, True, sol.status, sol.iterations)
