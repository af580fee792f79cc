"""Every rotation conversion the project needs, in one place, on scipy.

Sessions, LSL and OpenVR use scalar-last quaternions (x, y, z, w); MuJoCo and MJCF use
scalar-first (w, x, y, z); URDF uses fixed-axis roll-pitch-yaw. scipy does the arithmetic;
these wrappers fix the order, pick the w ≥ 0 hemisphere where a stream must not flip sign
between samples, and reject invalid inputs. Array arguments broadcast over leading axes.
"""

from __future__ import annotations

import warnings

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
    """(..., 3, 3) rotations → (..., 4) unit quaternions x, y, z, w with w ≥ 0."""
    r = np.asarray(rotation, np.float64)
    q = Rotation.from_matrix(r.reshape(-1, 3, 3)).as_quat()
    q *= np.where(q[:, 3:4] < 0, -1.0, 1.0)
    return q.reshape(*r.shape[:-2], 4)


def matrix_to_quat_wxyz(rotation: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations → (..., 4) unit quaternions w, x, y, z with w ≥ 0."""
    return np.roll(matrix_to_quat_xyzw(rotation), 1, axis=-1)


def rpy_to_matrix(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """URDF roll-pitch-yaw → (3, 3) rotation R = Rz(yaw) Ry(pitch) Rx(roll) (fixed axes)."""
    return Rotation.from_euler("xyz", [roll_rad, pitch_rad, yaw_rad]).as_matrix()


def axis_rotation(axis: str, angle_rad: float | np.ndarray) -> np.ndarray:
    """Rotations about one coordinate axis ('x', 'y' or 'z'): (...) angles → (..., 3, 3)."""
    angles = np.asarray(angle_rad, np.float64)
    matrices = Rotation.from_euler(axis, angles.reshape(-1, 1)).as_matrix()
    return matrices.reshape(*angles.shape, 3, 3)


def axis_angle_to_matrix(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rotation by `angle_rad` about `axis` (any length but zero) → (3, 3)."""
    a = np.asarray(axis, np.float64)
    return Rotation.from_rotvec(a / np.linalg.norm(a) * angle_rad).as_matrix()


def matrix_to_rpy(rotation: np.ndarray) -> tuple[float, float, float]:
    """Roll-pitch-yaw (URDF fixed-axis X-Y-Z) of a rotation: R = Rz(yaw) Ry(pitch) Rx(roll).

    At gimbal lock (pitch = ±90°) roll and yaw turn about the same axis; the whole turn goes
    into yaw and roll is 0."""
    rot = Rotation.from_matrix(np.asarray(rotation, np.float64))
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Gimbal lock detected")
        yaw, pitch, roll = rot.as_euler("ZYX")  # intrinsic Z-Y'-X'' = fixed-axis X, Y, Z
    return float(roll), float(pitch), float(yaw)


def rotvec_to_quat_xyzw(rotvec: np.ndarray) -> np.ndarray:
    """(..., 3) rotation vectors (axis × angle, rad) → (..., 4) quaternions x, y, z, w."""
    v = np.asarray(rotvec, np.float64)
    return Rotation.from_rotvec(v.reshape(-1, 3)).as_quat().reshape(*v.shape[:-1], 4)


def quat_multiply_xyzw(a_xyzw: np.ndarray, b_xyzw: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b (rotate by b, then by a) of (..., 4) quaternions x, y, z, w."""
    a, b = np.broadcast_arrays(np.asarray(a_xyzw, np.float64), np.asarray(b_xyzw, np.float64))
    product = Rotation.from_quat(a.reshape(-1, 4)) * Rotation.from_quat(b.reshape(-1, 4))
    return product.as_quat().reshape(a.shape)
