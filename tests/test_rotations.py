"""Rotation conversions: round trips, quaternion order and hemisphere, URDF rpy at gimbal lock."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dexemg_cli.errors import DexemgError
from dexemg_cli.rotations import (
    axis_angle_to_matrix,
    axis_rotation,
    matrix_to_quat_wxyz,
    matrix_to_quat_xyzw,
    matrix_to_rpy,
    quat_multiply_xyzw,
    quat_xyzw_to_matrix,
    rotvec_to_quat_xyzw,
)

R = Rotation.random(64, random_state=7).as_matrix()


def _rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF's convention written out: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    return axis_rotation("z", yaw) @ axis_rotation("y", pitch) @ axis_rotation("x", roll)


def test_quaternions_round_trip_in_both_orders_with_w_non_negative() -> None:
    q = matrix_to_quat_xyzw(R)
    assert q.shape == (64, 4) and (q[:, 3] >= 0).all()
    np.testing.assert_allclose(np.stack([quat_xyzw_to_matrix(x) for x in q]), R, atol=1e-12)
    np.testing.assert_allclose(matrix_to_quat_wxyz(R), np.roll(q, 1, axis=-1))
    assert matrix_to_quat_xyzw(R[0]).shape == (4,)


def test_invalid_quaternions_are_refused() -> None:
    for bad in ([0, 0, 0, 0], [np.nan, 0, 0, 1], [1, 0, 0]):
        with pytest.raises(DexemgError, match="invalid orientation quaternion"):
            quat_xyzw_to_matrix(np.array(bad, float))


def test_axis_rotations_follow_the_right_hand_rule_and_broadcast() -> None:
    quarter = axis_rotation("x", np.pi / 2)
    np.testing.assert_allclose(quarter @ [0, 1, 0], [0, 0, 1], atol=1e-15)  # +y → +z
    assert axis_rotation("y", np.zeros((5, 3))).shape == (5, 3, 3, 3)
    axis = np.array([1.0, 2.0, 2.0])
    np.testing.assert_allclose(axis_angle_to_matrix(3 * axis, 0.4) @ axis, axis, atol=1e-15)


@pytest.mark.parametrize("rpy", [(0.3, 0.2, -1.1), (-2.0, 1.2, 2.9), (0.2, np.pi / 2, 0.3),
                                 (0.2, -np.pi / 2, 0.3)])
def test_rpy_reproduces_the_rotation_including_gimbal_lock(rpy) -> None:
    rotation = _rpy_matrix(*rpy)
    np.testing.assert_allclose(_rpy_matrix(*matrix_to_rpy(rotation)), rotation, atol=1e-9)


def test_quaternion_product_composes_like_matrices() -> None:
    rotvec = np.random.default_rng(2).normal(size=(10, 3))
    rotvec[0] = 0.0  # the identity, where the half-angle formula has its limit
    qa = rotvec_to_quat_xyzw(rotvec)
    qb = matrix_to_quat_xyzw(R[:10])
    product = quat_multiply_xyzw(qa, qb)
    expected = Rotation.from_rotvec(rotvec).as_matrix() @ R[:10]
    got = np.stack([quat_xyzw_to_matrix(q) for q in product])
    np.testing.assert_allclose(got, expected, atol=1e-12)
    assert quat_multiply_xyzw(qa, qb[0]).shape == (10, 4)
