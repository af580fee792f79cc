"""One forward-kinematics pass per Gauss-Newton step, shared by every objective and constraint.

Why: pinocchio's `computeJointJacobians` gives, in one C++ call, every joint placement and the
world-frame motion axes `data.J` (6, nv). The Jacobian of any point p fixed to joint j is then
`J_lin + J_ang × p` over the joints supporting j, so keypoints and collision witness points are
all handled as vectorised numpy on one snapshot, without per-frame pinocchio calls.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from dexemg_cli.hands.robot import Robot

# ω × p row by row: (ω_y p_z − ω_z p_y, ω_z p_x − ω_x p_z, ω_x p_y − ω_y p_x); ω is J[3:6]
_ANG_A, _PT_A = np.array([4, 5, 3]), np.array([2, 0, 1])
_ANG_B, _PT_B = np.array([5, 3, 4]), np.array([1, 2, 0])


class Kinematics:
    """Snapshot of placements and Jacobians at one configuration (pinocchio order)."""

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        nv = robot.model.nv
        self.nv = nv
        # support[j, v]: dof v moves joint j's frame.
        self.support = np.zeros((robot.model.njoints, nv))
        for j in range(1, robot.model.njoints):
            for k in robot.model.supports[j]:
                if k > 0:
                    jm = robot.model.joints[k]
                    self.support[j, jm.idx_v : jm.idx_v + jm.nv] = 1.0
        self.rotations = np.zeros((robot.model.njoints, 3, 3))
        self.translations = np.zeros((robot.model.njoints, 3))
        self.J = np.zeros((6, nv))
        self.version = 0  # bumped on every recomputation; consumers cache on it
        self._q = np.full(robot.model.nq, np.nan)

    def update(self, q_pin: np.ndarray) -> None:
        """Compute placements and the joint Jacobian stack at q (pinocchio order); a repeated
        q (the next frame starts where the last one ended) costs nothing."""
        if np.array_equal(q_pin, self._q):
            return
        self._q[:] = q_pin
        self.version += 1
        pin.computeJointJacobians(self.model, self.data, q_pin)
        h = np.array([m.homogeneous for m in self.data.oMi])
        self.rotations = h[:, :3, :3]
        self.translations = h[:, :3, 3]
        self.J = self.data.J

    def frame_anchors(self, frame_names: list[str] | tuple[str, ...]) -> tuple[np.ndarray,
                                                                                np.ndarray]:
        """(parent joint (K,), offset in that joint's frame (K, 3)) of named frames."""
        joints, offsets = [], []
        for name in frame_names:
            f = self.model.frames[self.robot.frame_id(name)]
            joints.append(f.parentJoint)
            offsets.append(f.placement.translation)
        return np.array(joints, dtype=np.int64), np.array(offsets).reshape(-1, 3)

    def points(self, joints: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """World positions (K, 3) of points fixed to `joints` at `offsets` (joint frame)."""
        return (self.rotations[joints] @ offsets[:, :, None])[:, :, 0] + self.translations[joints]

    def point_jacobians(self, joints: np.ndarray, points_m: np.ndarray) -> np.ndarray:
        """Linear-velocity Jacobians (K, 3, nv) of world points fixed to `joints`."""
        J = self.J
        # v_p = v_O + ω × p for the world-frame spatial axes stored in data.J, all three rows
        # in one broadcast: row i is lin_i + ang_(i+1) p_(i+2) − ang_(i+2) p_(i+1) (indices
        # mod 3), the same operations in the same order as written out per row.
        jac = J[_ANG_A][None] * points_m[:, _PT_A, None]
        jac += J[:3][None]  # lin + a·p == a·p + lin exactly (addition commutes in IEEE)
        jac -= J[_ANG_B][None] * points_m[:, _PT_B, None]
        jac *= self.support[joints][:, None, :]
        return jac
