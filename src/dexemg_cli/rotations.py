"""Rotation matrix ↔ quaternion, in both orders the project meets.

Sessions, LSL and OpenVR use scalar-last (x, y, z, w); MuJoCo and MJCF use scalar-first
(w, x, y, z). scipy does the arithmetic; these wrappers fix the order, pick the w ≥ 0
hemisphere (so a pose never flips sign between samples) and reject invalid inputs.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from dexemg_cli.errors import DexemgError


def quat_xyzw_to_matrix(q_xyzw: np.ndarray) -> np.ndarray:
    """(4,) quaternion x, y, z, w → (3, 3) rotation; normalises to absorb sensor drift."""
    q = np.asarray(q_xyzw, np.float64)
    norm = float(np.linalg.norm(q))
    if q.shape != (4,) or not np.isfinite(norm) or norm < 1e-9:
        raise DexemgError(f"invalid orientation quaternion {q.tolist()}")
    return Rotation.from_quat(q / norm).as_matrix()


def matrix_to_quat_xyzw(rotation: np.ndarray) -> np.ndarray:
    """(3, 3) rotation → (4,) unit quaternion x, y, z, w with w ≥ 0."""
    q = Rotation.from_matrix(np.asarray(rotation, np.float64)).as_quat()
    return q if q[3] >= 0 else -q


def matrix_to_quat_wxyz(rotation: np.ndarray) -> np.ndarray:
    """(3, 3) rotation → (4,) unit quaternion w, x, y, z with w ≥ 0."""
    x, y, z, w = matrix_to_quat_xyzw(rotation)
    return np.array([w, x, y, z])


def rpy_to_matrix(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """URDF roll-pitch-yaw → (3, 3) rotation R = Rz(yaw) Ry(pitch) Rx(roll) (fixed axes)."""
    return Rotation.from_euler("xyz", [roll_rad, pitch_rad, yaw_rad]).as_matrix()
