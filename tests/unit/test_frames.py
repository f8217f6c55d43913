"""Rotation helpers: conversions tested both ways."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mhg_geometry.rotations import (
    euler_from_rotation,
    quaternion_from_rotation,
    quaternion_vectors,
    rotation_exp,
    rotation_from_euler,
    rotation_from_quaternion,
    wrap_angle,
)

angles = st.tuples(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1))


@given(angles)
def test_euler_round_trip(a: tuple[float, float, float]) -> None:
    back = euler_from_rotation(rotation_from_euler(*a))
    np.testing.assert_allclose(back, a, atol=1e-9)


@given(angles)
def test_quaternion_round_trip(a: tuple[float, float, float]) -> None:
    r = rotation_from_euler(*a)
    np.testing.assert_allclose(rotation_from_quaternion(quaternion_from_rotation(r)), r, atol=1e-12)


def test_quaternion_convention_is_body_to_ned() -> None:
    """A +90 degree yaw quaternion maps body-forward onto east."""
    q = np.array([math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])
    np.testing.assert_allclose(rotation_from_quaternion(q) @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)


def test_rotation_exp_matches_euler_for_a_pure_roll() -> None:
    np.testing.assert_allclose(rotation_exp(np.array([0.3, 0.0, 0.0])), rotation_from_euler(0.3, 0, 0), atol=1e-15)


def test_zero_quaternion_is_refused() -> None:
    with pytest.raises(ValueError, match="no direction"):
        rotation_from_quaternion(np.zeros(4))


@given(st.floats(-100.0, 100.0))
def test_wrap_angle_lands_in_range_and_keeps_the_angle(a: float) -> None:
    w = wrap_angle(a)
    assert -math.pi <= w < math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)
    assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9)


def test_batched_quaternion_vectors_match_the_one_at_a_time_conversion_even_at_a_half_turn() -> None:
    rng = np.random.default_rng(2)
    rotations = [rotation_from_euler(*rng.uniform(-3.0, 3.0, 3)) for _ in range(20)]
    rotations.append(rotation_exp(np.array([0.0, math.pi, 0.0])))  # w = 0: the fallback path
    batch = quaternion_vectors(np.array(rotations))
    for r, vector in zip(rotations, batch, strict=True):
        assert np.allclose(vector, quaternion_from_rotation(r)[1:], atol=1e-9)
