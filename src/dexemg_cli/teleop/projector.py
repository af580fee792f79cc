"""Collision-free projection of a joint command: the teleop safety layer's last stage.

The teleop loop gets joint angles from a model, not keypoints, so its question is "is this
pose in self-collision, and if so, what is the nearest pose that is not?". The answer uses the
retarget kinematics and collision model: the exact coal check, then a few QPs on Δq that
minimise the distance to the commanded pose under joint limits, a trust region and
linearised clearance rows (each with a heavily weighted slack, so the QP is always feasible).
A QP that fails or a pose still in collision falls back to the previous, collision-free pose.
"""

from __future__ import annotations

import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.robot import Robot, load_robot
from dexemg_cli.retarget.collision import CollisionModel
from dexemg_cli.retarget.constraints import CollisionConstraint, JointLimits, TrustRegion
from dexemg_cli.retarget.coupling import CoupledBackend, free_size
from dexemg_cli.retarget.kinematics import Kinematics
from dexemg_cli.retarget.qp import QPBackend, QpsolversBackend
from dexemg_cli.retarget.step import StepProblem, assemble, solve_step
from dexemg_cli.retarget.terms import Objective

_SLACK_WEIGHT = 1e6  # per mm² of clearance given up; the QP stays feasible when rows conflict


class _PoseTerm:
    """‖q + Δq − q_target‖² (H = 2I, c = 2(q − q_target)): stay nearest the commanded pose."""

    def __init__(self, nv: int) -> None:
        self._H = 2.0 * np.eye(nv)
        self.q_target: np.ndarray = np.zeros(nv)

    def qp_objective(self, kin: Kinematics, q: np.ndarray) -> Objective:
        return Objective(self._H, 2.0 * (q - self.q_target))


class SafetyProjector:
    """`project(q_target, q_prev) -> (q_safe, changed)`; joints in the robot's joint order.

    robot: a hand name or URDF `load_robot` knows, or a loaded `Robot` (teleop passes the one
    its safety layer uses). solver: the qpsolvers backend of each step (DAQP by default).
    """

    def __init__(self, robot: str | Robot = "wave22", side: str = "right",
                 margin_m: float = 0.001, iterations: int = 8, activation_m: float = 0.012,
                 max_pairs: int = 16, solver: str = "daqp") -> None:
        self.robot = robot if isinstance(robot, Robot) else load_robot(robot, side)
        self.kin = Kinematics(self.robot)
        self.collision = CollisionModel(self.robot)
        self.rows = CollisionConstraint(self.collision, margin_m, activation_m, max_pairs)
        model = self.robot.model
        self.limits = JointLimits(model.lowerPositionLimit.copy(), model.upperPositionLimit.copy())
        self.trust = TrustRegion(0.3)
        self.iterations = iterations
        self.solver = solver
        # argmin ‖Δq + (q − q_target)‖² + w‖s‖² under the box and the clearance rows with
        # slack. DAQP (dual active set, dense) solves this 22 + k variable problem exactly;
        # OSQP through qpsolvers needs a fresh setup per call and sometimes stops at its
        # iteration limit (benchmarks/teleop/teleop_projector.py compares them).
        self._qp: QPBackend = QpsolversBackend(solver, free_size(self.robot))
        if self.robot.couplings:  # mimic joints: solve in the free joints, keep them coupled
            self._qp = CoupledBackend(self._qp, self.robot)
        self._pose = _PoseTerm(self.kin.nv)
        self._problem = StepProblem((self._pose,), (self.limits, self.trust))
        self.projections = 0  # commands that needed the QP
        self.fallbacks = 0  # ... of which the QP could not clear: the previous pose was kept
        self.qp_failures = 0  # QP solves that reported no solution

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.robot.joint_names

    def distance_m(self, q_rad: np.ndarray) -> float:
        """Exact minimum distance over the checked pairs (inf when every pair clears 0 m)."""
        return self._distance(self.robot.to_pin(np.asarray(q_rad, float)))

    def _distance(self, q_pin: np.ndarray) -> float:
        self.kin.update(q_pin)
        d, _ = self.collision.exact_min_distance(self.kin)
        return d

    def project(self, q_target_rad: np.ndarray, q_prev_rad: np.ndarray) -> tuple[np.ndarray, bool]:
        """A collision-free, within-limits pose near `q_target_rad`, and whether it differs.

        Falls back to `q_prev_rad` (clipped) when the projection cannot clear the collision;
        a non-finite input is a caller bug the safety layer never makes, so it raises.
        """
        target = np.asarray(q_target_rad, float)
        if not np.all(np.isfinite(target)):
            raise DexemgError("collision projection got a non-finite joint command")
        lo, hi = self.robot.lower_rad, self.robot.upper_rad
        clipped = self.robot.couple(np.clip(target, lo, hi))
        changed = bool(np.any(clipped != target))
        q_t = self.robot.to_pin(clipped)
        if self._distance(q_t) >= 0:
            return clipped, changed
        self.projections += 1
        q = q_t.copy()
        self._pose.q_target = q_t
        for _ in range(self.iterations):
            self.kin.update(q)
            step = assemble(self._problem, self.kin, q)
            soft = self.rows.qp_constraint(self.kin, q)
            sol, dq = solve_step(step, self._qp, soft, _SLACK_WEIGHT)
            if not sol.ok:
                self.qp_failures += 1
                break
            q = np.clip(q + dq, self.limits.lower, self.limits.upper)
            if soft is None or np.max(np.abs(sol.dq)) < 1e-4:
                break
        if self._distance(q) >= 0:
            return self.robot.from_pin(q), True
        self.fallbacks += 1
        prev = np.clip(np.asarray(q_prev_rad, float), lo, hi)
        return prev, True
