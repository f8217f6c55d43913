"""Mocap frame conventions to NED/FRD and back."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mhg_geometry.rotations import quaternion_from_rotation, rotation_from_quaternion
from mocap.frames import WorldFrame, pose_from_ned, pose_to_ned

unit_quaternions = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1)
positions = st.lists(st.floats(-100, 100), min_size=3, max_size=3)


@pytest.mark.parametrize("frame", list(WorldFrame))
@given(p=positions, q=unit_quaternions)
def test_round_trip_through_every_frame(frame: WorldFrame, p: list[float], q: list[float]) -> None:
    q_unit = np.array(q) / np.linalg.norm(q)
    p_f, q_f = pose_from_ned(np.array(p), q_unit, frame)
    p_back, q_back = pose_to_ned(p_f, q_f, frame)
    np.testing.assert_allclose(p_back, p, atol=1e-9)
    np.testing.assert_allclose(rotation_from_quaternion(q_back), rotation_from_quaternion(q_unit), atol=1e-9)


def test_z_up_axes() -> None:
    """Up in a Z-up lab is -z in NED; the lab's +y (left) is west, -y in NED."""
    p, _ = pose_to_ned(np.array([1.0, 2.0, 3.0]), np.array([1.0, 0, 0, 0]), WorldFrame.Z_UP)
    np.testing.assert_allclose(p, [1.0, -2.0, -3.0])


def test_y_up_axes() -> None:
    """OptiTrack: +y is up (NED -z), +z is right (NED +y east)."""
    p, _ = pose_to_ned(np.array([1.0, 2.0, 3.0]), np.array([1.0, 0, 0, 0]), WorldFrame.Y_UP)
    np.testing.assert_allclose(p, [1.0, 3.0, -2.0])


def test_a_yaw_left_in_z_up_is_a_negative_yaw_in_ned() -> None:
    """+90 degrees about Z-up's z (counter-clockwise seen from above) turns the nose west: NED yaw -90."""
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
    _, q_ned = pose_to_ned(np.zeros(3), np.array([c, 0.0, 0.0, s]), WorldFrame.Z_UP)
    nose = rotation_from_quaternion(q_ned) @ np.array([1.0, 0.0, 0.0])
    np.testing.assert_allclose(nose, [0.0, -1.0, 0.0], atol=1e-12)


def test_level_body_is_identity_in_every_frame_that_turns_world_and_body_alike() -> None:
    for frame in WorldFrame:
        _, q = pose_from_ned(np.zeros(3), np.array([1.0, 0, 0, 0]), frame)
        if frame is WorldFrame.ENU:  # REP 103 turns world and body differently: nose north is yaw +90 deg
            np.testing.assert_allclose(q, [np.sqrt(0.5), 0, 0, np.sqrt(0.5)], atol=1e-12)
        else:
            np.testing.assert_allclose(q, [1.0, 0, 0, 0], atol=1e-12)


def test_labels_parse_both_ways() -> None:
    for frame in WorldFrame:
        assert WorldFrame.from_label(frame.label) is frame
    with pytest.raises(ValueError, match="known"):
        WorldFrame.from_label("x_up")
    np.testing.assert_allclose(quaternion_from_rotation(np.eye(3)), [1, 0, 0, 0])
