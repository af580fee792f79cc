"""Constraints of the per-step QP on Δq, and the contract every constraint meets.

A constraint returns, at the current configuration (the `Kinematics` snapshot and q, pinocchio
order), one of:

- `Box(lower, upper)`: lower ≤ Δq ≤ upper (joint limits, the per-frame velocity bound, the
  Gauss-Newton trust region); the solver intersects every box;
- `Rows(A, lower, upper)`: linear rows lower ≤ A Δq ≤ upper that must hold; the solver stacks
  them (a set that cannot be met makes the step QP infeasible, and the frame is held);
- None: nothing to constrain this step.

The collision constraint gives soft rows d + nᵀ(J_b − J_a)Δq + s ≥ d_min, one per close pair,
with a slack s ≥ 0 that the solver penalises so the QP is never infeasible; the solver adds them
lazily (only when a step would end too close, see `solver`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from dexemg_cli.retarget.collision import CollisionModel
from dexemg_cli.retarget.kinematics import Kinematics
from dexemg_cli.retarget.qp import Rows
from dexemg_cli.retarget.terms import MM_PER_M

__all__ = ["Box", "CollisionConstraint", "Constraint", "JointLimits", "Rows", "TrustRegion",
           "VelocityBound"]


@dataclass(frozen=True)
class Box:
    """lower ≤ Δq ≤ upper, (nv,) each, radians; ±inf for no bound."""

    lower: np.ndarray
    upper: np.ndarray


class Constraint(Protocol):
    """A constraint of the step QP."""

    def qp_constraint(self, kin: Kinematics, q: np.ndarray) -> Box | Rows | None: ...


class JointLimits:
    """q + Δq within the URDF limits (pinocchio order)."""

    def __init__(self, lower_rad: np.ndarray, upper_rad: np.ndarray) -> None:
        self.lower = lower_rad
        self.upper = upper_rad

    def bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.lower - q, self.upper - q

    def qp_constraint(self, kin: Kinematics, q: np.ndarray) -> Box:
        return Box(*self.bounds(q))


class VelocityBound:
    """|q + Δq − q_prev| ≤ v_max · dt between consecutive emitted frames."""

    def __init__(self, max_velocity_rad_s: float) -> None:
        self.max_velocity_rad_s = max_velocity_rad_s
        self.q_prev: np.ndarray | None = None
        self.dt_s: float | None = None

    def bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        if self.q_prev is None or self.dt_s is None:
            return None
        reach = self.max_velocity_rad_s * self.dt_s
        return self.q_prev - reach - q, self.q_prev + reach - q

    def qp_constraint(self, kin: Kinematics, q: np.ndarray) -> Box | None:
        b = self.bounds(q)
        return None if b is None else Box(*b)


class TrustRegion:
    """|Δq| ≤ max_step: keeps each linearisation honest."""

    def __init__(self, max_step_rad: float) -> None:
        self.max_step_rad = max_step_rad
        self._box: Box | None = None  # the same every step: built once per size and radius

    def bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = np.full_like(q, self.max_step_rad)
        return -s, s

    def qp_constraint(self, kin: Kinematics, q: np.ndarray) -> Box:
        box = self._box
        if box is None or len(box.upper) != len(q) or box.upper[0] != self.max_step_rad:
            box = self._box = Box(*self.bounds(q))
        return box


class CollisionConstraint:
    """Linearised clearance rows for the closest pairs, from coal distances and witness points."""

    def __init__(self, collision: CollisionModel, margin_m: float, activation_m: float,
                 capacity: int) -> None:
        self.collision = collision
        self.margin_m = margin_m
        self.activation_m = activation_m
        self.capacity = capacity
        self._no_upper = np.full(capacity, np.inf)

    def qp_constraint(self, kin: Kinematics, q: np.ndarray) -> Rows | None:
        """Soft rows A Δq ≥ lower (mm), one per pair within the activation distance of `kin`;
        the solver gives each a penalised slack."""
        A, lower, n = self.rows(kin)
        if n == 0:
            return None
        if len(self._no_upper) < n:  # the capacity was raised (a repair's wider working set)
            self._no_upper = np.full(n, np.inf)
        return Rows(A[:n], lower[:n], self._no_upper[:n])

    def rows(self, kin: Kinematics) -> tuple[np.ndarray, np.ndarray, int]:
        """(A (capacity, nv) in mm/rad, lower (capacity,) in mm, number of rows in use)."""
        A = np.zeros((self.capacity, kin.nv))
        lower = np.full(self.capacity, -np.inf)
        # Nothing within reach of the activation distance (one C++ pass says so): no rows, and
        # the vectorised broad phase is skipped altogether.
        if self.collision.exact_min_distance(kin)[0] >= self.activation_m:
            return A, lower, 0
        pairs, dist, pa, pb, normal = self.collision.close_pairs(kin, self.activation_m,
                                                                 self.capacity)
        n = len(pairs)
        if n == 0:
            return A, lower, 0
        ja, jb = self.collision.pair_joints(pairs)
        jac = kin.point_jacobians(np.concatenate([ja, jb]), np.concatenate([pa, pb]))
        A[:n] = (normal[:, None, :] @ (jac[n:] - jac[:n]))[:, 0, :] * MM_PER_M
        lower[:n] = (self.margin_m - dist) * MM_PER_M
        return A, lower, n
