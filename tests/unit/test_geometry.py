"""mhg_geometry against an independent implementation (scipy's Rotation), one body and batches."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mhg_geometry.frames import NED_TO_FRAME, frame_from_ned, ned_from_frame
from mhg_geometry.rotations import (
    euler_from_quaternion,
    quaternion_from_rotation,
    quaternion_from_rotation_vector,
    quaternion_multiply,
    rotation_from_quaternion,
    yaw_from_quaternion,
)

RNG = np.random.default_rng(5)
Q = RNG.normal(size=(50, 4))
Q /= np.linalg.norm(Q, axis=1)[:, None]


def _scipy(q: np.ndarray) -> Rotation:
    return Rotation.from_quat(np.roll(q, -1, axis=-1))  # scipy is scalar-last


def test_rotation_matrices_of_one_quaternion_and_of_a_batch_are_scipys() -> None:
    np.testing.assert_allclose(rotation_from_quaternion(Q), _scipy(Q).as_matrix(), atol=1e-12)
    for q in Q[:5]:
        np.testing.assert_allclose(rotation_from_quaternion(q), _scipy(q).as_matrix(), atol=1e-12)
        np.testing.assert_allclose(rotation_from_quaternion(3.0 * q), _scipy(q).as_matrix(), atol=1e-12)


def test_a_quaternion_without_direction_is_refused_alone_and_in_a_batch() -> None:
    with pytest.raises(ValueError, match="no direction"):
        rotation_from_quaternion(np.zeros(4))
    with pytest.raises(ValueError, match="no direction"):
        rotation_from_quaternion(np.array([[1.0, 0, 0, 0], [np.nan, 0, 0, 0]]))


def test_products_compose_like_scipy_b_first_then_a() -> None:
    a, b = Q[:25], Q[25:]
    np.testing.assert_allclose(
        rotation_from_quaternion(quaternion_multiply(a, b)), (_scipy(a) * _scipy(b)).as_matrix(), atol=1e-12
    )
    np.testing.assert_allclose(quaternion_multiply(Q[0], Q[1]), quaternion_multiply(Q[:1], Q[1:2])[0])


def test_rotation_vectors_are_scipys_including_zero() -> None:
    phi = RNG.normal(size=(20, 3))
    phi[0] = 0.0
    q = quaternion_from_rotation_vector(phi)
    np.testing.assert_allclose(rotation_from_quaternion(q), Rotation.from_rotvec(phi).as_matrix(), atol=1e-12)
    np.testing.assert_array_equal(q[0], [1.0, 0.0, 0.0, 0.0])
    for one, row in zip(phi[:5], q[:5], strict=True):  # the plain-float path for one vector agrees
        np.testing.assert_allclose(quaternion_from_rotation_vector(one), row, atol=1e-15)


def test_yaw_and_euler_angles_are_scipys_zyx() -> None:
    zyx = _scipy(Q).as_euler("ZYX")
    np.testing.assert_allclose(yaw_from_quaternion(Q), zyx[:, 0], atol=1e-12)
    assert float(yaw_from_quaternion(Q[3])) == pytest.approx(zyx[3, 0], abs=1e-12)
    roll, pitch, yaw = euler_from_quaternion(Q)
    np.testing.assert_allclose(np.column_stack([yaw, pitch, roll]), zyx, atol=1e-12)


def test_shepperd_round_trips_with_w_positive() -> None:
    for q in Q[:10]:
        back = quaternion_from_rotation(rotation_from_quaternion(q))
        np.testing.assert_allclose(back, q if q[0] >= 0 else -q, atol=1e-12)


@pytest.mark.parametrize("frame_id", sorted(NED_TO_FRAME))
def test_frame_conversion_is_the_matrix_conjugation_and_inverts(frame_id: int) -> None:
    c = NED_TO_FRAME[frame_id]
    assert np.linalg.det(c) == pytest.approx(1.0)  # proper rotations: the quaternion shortcut holds
    p = RNG.normal(size=(50, 3))
    p_f, q_f = frame_from_ned(p, Q, frame_id)
    np.testing.assert_allclose(p_f, p @ c.T)
    np.testing.assert_allclose(rotation_from_quaternion(q_f), c @ rotation_from_quaternion(Q) @ c.T, atol=1e-12)
    assert np.all(q_f[:, 0] >= 0)
    p_back, q_back = ned_from_frame(p_f, q_f, frame_id)
    np.testing.assert_allclose(p_back, p, atol=1e-12)
    np.testing.assert_allclose(rotation_from_quaternion(q_back), rotation_from_quaternion(Q), atol=1e-12)
    one_p, one_q = frame_from_ned(p[0], Q[0], frame_id)
    np.testing.assert_allclose(one_p, p_f[0])
    np.testing.assert_allclose(one_q, q_f[0])
