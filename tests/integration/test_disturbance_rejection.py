"""Offset-free control through the whole stack in memory (mocap noise, the estimator, vehicle_sim's
rate loop and motors): a vehicle holding at hover is engaged afresh (the controller reset to the
believed hover thrust, as taking over a flying vehicle does) with an unmodelled disturbance acting,
and the default's disturbance observer takes it out within seconds, while the vehicle holds (its
mission clock stopped), where the position integral it replaced takes tens of seconds."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gateway.config import shipped_vehicle
from gateway.control.tuning import Tuning, default_tuning
from gateway.core import GatewaySettings
from stack.in_memory import stack
from vehicle_sim.link import LinkProfile
from vehicle_sim.model import preset
from vehicle_sim.sim import SimSettings, Simulation, VehicleSpec

WEIGHT_N = 1.5 * 9.80665
INTEGRAL = replace(default_tuning(), disturbance_time_constant_s=0.0, position_integral_per_s2=2.0)


def _engaged_at_hover(disturbance: str, tuning: Tuning) -> tuple[float, float]:
    """RMS error over 3-10 s after the engagement and the largest error over 0-10 s (m)."""
    model = preset("iris")
    if disturbance == "mass":
        model = model.scaled(mass_scale=1.1)
    elif disturbance == "thrust":
        model = model.scaled(thrust_scale=0.9)  # a sagging battery
    spec = VehicleSpec("vehicle1", model, np.zeros(3), 1, 14580, ("127.0.0.1", 14540))
    sim = Simulation([spec], SimSettings(uplink=LinkProfile(), downlink=LinkProfile(), seed=7), 0.0)
    s = stack(GatewaySettings(shipped_vehicle("iris"), tuning, link_latency_s=0.0, mission_step_test=False), sim)
    return s.engaged_at_hover(np.array([0.1 * WEIGHT_N, 0.0, 0.0]) if disturbance == "side" else None)


@pytest.mark.slow
@pytest.mark.parametrize("disturbance", ["mass", "thrust", "side"])
def test_the_observer_takes_out_a_tenth_of_the_weight_within_seconds_of_engaging(disturbance: str) -> None:
    rms, largest = _engaged_at_hover(disturbance, default_tuning())
    assert rms < 0.002  # the goal; measured 1.1 mm (the hover noise floor without a disturbance)
    assert largest <= 0.06  # measured 33-40 mm: the sag before the first innovations (goal: 1 cm)


@pytest.mark.slow
def test_the_position_integral_is_still_far_off_three_seconds_after_engaging() -> None:
    rms, _ = _engaged_at_hover("mass", INTEGRAL)
    assert rms > 0.015  # measured 30 mm
