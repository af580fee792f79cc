"""Objective terms of the per-step QP on Δq, and the contract every term meets.

A term returns its contribution `Objective(H, c)` to the cost ½ΔqᵀHΔq + cᵀΔq at the current
configuration (the `Kinematics` snapshot and q, pinocchio order), or None when it has nothing
to add this step; the solver sums the contributions of its terms. A new term is a new small
class with that one method: the solver never changes.

Units: positions in millimetres inside the QP, so weights read as "mm² of residual" and the
problem stays well scaled for OSQP.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from dexemg_cli.retarget.kinematics import Kinematics

MM_PER_M = 1000.0


@dataclass(frozen=True)
class Objective:
    """Cost ½ΔqᵀHΔq + cᵀΔq: H (nv, nv) symmetric positive semi-definite, c (nv,)."""

    H: np.ndarray
    c: np.ndarray


class Term(Protocol):
    """An objective term of the step QP."""

    def qp_objective(self, kin: Kinematics, q: np.ndarray) -> Objective | None: ...


class _Diagonal:
    """Cached weight·I for the damping terms (no allocation per step)."""

    def __init__(self) -> None:
        self._H: np.ndarray | None = None
        self._weight = 0.0

    def eye(self, nv: int, weight: float) -> np.ndarray:
        if self._H is None or self._H.shape[0] != nv or self._weight != weight:
            self._H = weight * np.eye(nv)
            self._weight = weight
        return self._H


class KeypointTerm:
    """Σᵢ wᵢ ‖pᵢ(q) + Jᵢ Δq − tᵢ‖²: robot frames pulled onto (scaled) human keypoints."""

    def __init__(self, kin: Kinematics, frame_names: tuple[str, ...], weights: np.ndarray) -> None:
        self.joints, self.offsets = kin.frame_anchors(frame_names)
        self.weights = np.asarray(weights, float)
        self._w3x2 = 2.0 * np.repeat(self.weights, 3)
        self.targets_m = np.zeros((len(frame_names), 3))

    def set_targets(self, targets_m: np.ndarray) -> None:
        """Targets (K, 3) in the robot base frame, metres."""
        self.targets_m = targets_m

    def qp_objective(self, kin: Kinematics, q: np.ndarray) -> Objective:
        p = kin.points(self.joints, self.offsets)
        jac = kin.point_jacobians(self.joints, p).reshape(-1, kin.nv) * MM_PER_M
        err = (p - self.targets_m).reshape(-1) * MM_PER_M
        wj = jac * self._w3x2[:, None]
        return Objective(jac.T @ wj, wj.T @ err)

    def residuals_m(self, kin: Kinematics) -> np.ndarray:
        """Per-keypoint distance (K,) at the last `kin.update`."""
        p = kin.points(self.joints, self.offsets)
        return np.linalg.norm(p - self.targets_m, axis=1)


class PreviousFrameTerm:
    """λ ‖q + Δq − q_prev‖²: small damping toward the previous frame (smooth, unique)."""

    def __init__(self, weight: float) -> None:
        self.weight = weight
        self.q_prev: np.ndarray | None = None
        self._eye = _Diagonal()

    def qp_objective(self, kin: Kinematics, q: np.ndarray) -> Objective | None:
        if self.q_prev is None or self.weight == 0:
            return None
        w2 = 2.0 * self.weight
        d = q - self.q_prev
        d *= w2
        return Objective(self._eye.eye(kin.nv, w2), d)


class StepDampingTerm:
    """μ ‖Δq‖²: Levenberg damping so a step near a singular pose stays short."""

    def __init__(self, weight: float) -> None:
        self.weight = weight
        self._eye = _Diagonal()
        self._zero = np.zeros(0)

    def qp_objective(self, kin: Kinematics, q: np.ndarray) -> Objective | None:
        if self.weight == 0:
            return None
        if self._zero.shape[0] != kin.nv:
            self._zero = np.zeros(kin.nv)
        return Objective(self._eye.eye(kin.nv, 2.0 * self.weight), self._zero)
