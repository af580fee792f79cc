"""One differential-IK step: objective terms and constraints at a configuration, summed into
one QP on Δq and solved by a back-end.

Why one function: the retargeter's Gauss-Newton loop and the teleop collision projector both
take steps of this form (terms → (H, c), constraints → box and hard rows, soft clearance rows
with a penalised slack); with one `assemble`/`solve_step` pair a change to how a step is built
or bounded reaches both.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dexemg_cli.retarget.constraints import Box, Constraint
from dexemg_cli.retarget.kinematics import Kinematics
from dexemg_cli.retarget.qp import QPBackend, Rows, StepSolution
from dexemg_cli.retarget.terms import Objective, Term


@dataclass(frozen=True)
class StepProblem:
    """What every step QP of a solver is made of: its objective terms and its constraints
    (boxes are intersected, rows stacked as hard rows)."""

    terms: Sequence[Term]
    constraints: Sequence[Constraint]


@dataclass(frozen=True)
class StepQP:
    """One step's QP at a configuration: ½ΔqᵀHΔq + cᵀΔq, lower ≤ Δq ≤ upper, hard rows."""

    H: np.ndarray
    c: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    hard: Rows | None


def _clip(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """np.clip for finite arrays in the hot loop, at a third of its call overhead."""
    return np.minimum(np.maximum(x, lo), hi)


def assemble(problem: StepProblem, kin: Kinematics, q: np.ndarray,
             H_out: np.ndarray | None = None, c_out: np.ndarray | None = None) -> StepQP:
    """Every term and constraint at (kin, q): the summed objective (written into H_out and
    c_out when given, so a loop allocates nothing) and the intersected box and stacked rows."""
    n = kin.nv
    H = np.zeros((n, n)) if H_out is None else H_out
    c = np.zeros(n) if c_out is None else c_out
    H.fill(0.0)
    c.fill(0.0)
    for term in problem.terms:
        obj: Objective | None = term.qp_objective(kin, q)
        if obj is not None:
            H += obj.H
            c += obj.c
    lo = hi = None
    rows: list[Rows] = []
    for con in problem.constraints:
        out = con.qp_constraint(kin, q)
        if isinstance(out, Box):
            if lo is None or hi is None:  # set together
                lo, hi = out.lower, out.upper
            else:
                lo, hi = np.maximum(lo, out.lower), np.minimum(hi, out.upper)
        elif isinstance(out, Rows):
            rows.append(out)
        elif out is not None:
            raise TypeError(f"{type(con).__name__}.qp_constraint returned {type(out).__name__}"
                            "; expected Box, Rows or None")
    if lo is None or hi is None:
        lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
    hi = np.maximum(hi, lo)
    if not rows:
        hard = None
    elif len(rows) == 1:
        hard = rows[0]
    else:
        hard = Rows(np.vstack([r.A for r in rows]), np.concatenate([r.lower for r in rows]),
                    np.concatenate([r.upper for r in rows]))
    return StepQP(H, c, lo, hi, hard)


def solve_step(step: StepQP, backend: QPBackend, soft: Rows | None = None,
               slack_weight: float = 0.0) -> tuple[StepSolution, np.ndarray]:
    """The back-end's solution of the step with the soft rows (each with a slack penalised by
    `slack_weight`), and its Δq clipped to the box (zeros when the QP has no solution)."""
    sol = backend.solve(step.H, step.c, step.lower, step.upper, step.hard, soft, slack_weight)
    if not sol.ok:
        return sol, np.zeros_like(step.c)
    return sol, _clip(sol.dq, step.lower, step.upper)
