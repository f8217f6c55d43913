"""Seeded random flight states for property tests of Σ (tilts, speeds, thrusts, drag)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mhg_geometry.rotations import rotation_exp, rotation_from_euler
from tests.support.plant import Array


@dataclass(frozen=True)
class FlightState:
    """One random state: rotation body->NED, NED velocity, thrust, drag c̄, mass, beta, input u."""

    r: Array
    v: Array
    thrust_n: float
    cbar: float
    mass_kg: float
    beta: float
    u: Array


def random_states(count: int, seed: int, g: float) -> list[FlightState]:
    """Tilts of the thrust axis up to 60 degrees, speeds up to 5 m/s, thrust 0.3-2 m g, c̄ up to 0.1 s/m."""
    rng = np.random.default_rng(seed)
    states = []
    for _ in range(count):
        tilt = np.radians(60.0) * np.sqrt(rng.uniform())
        heading = rng.uniform(-np.pi, np.pi)
        axis = np.array([np.cos(heading), np.sin(heading), 0.0])
        r = rotation_from_euler(0.0, 0.0, rng.uniform(-np.pi, np.pi)) @ rotation_exp(tilt * axis)
        direction = rng.normal(size=3)
        v = direction / np.linalg.norm(direction) * rng.uniform(0.0, 5.0)
        mass = rng.uniform(0.03, 2.0)
        thrust = rng.uniform(0.3, 2.0) * mass * g
        states.append(
            FlightState(
                r, v, thrust, rng.uniform(0.0, 0.1), mass, rng.uniform(0.05, 5.0), rng.normal(size=3) * mass * g
            )
        )
    return states
