"""Offset-free control through the whole stack in memory (mocap noise, the estimator, vehicle_sim's
rate loop and motors), a vehicle taken over at hover with an unmodelled disturbance acting (10%
heavier, a 10% weaker thrust curve, a side push of a tenth of the weight): from its autopilot's
own hover the observer starts knowing it; from the believed hover thrust the default's observer
learns it within seconds, where the position integral it replaced takes tens of seconds; a steady
push the gateway held the vehicle against is read from its tilt."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gateway.config import shipped_vehicle
from gateway.control.tuning import Tuning, default_tuning
from gateway.core import GatewaySettings
from stack.in_memory import StackInMemory, stack
from vehicle_sim.link import LinkProfile
from vehicle_sim.model import preset
from vehicle_sim.sim import SimSettings, Simulation, VehicleSpec

WEIGHT_N = 1.5 * 9.80665
INTEGRAL = replace(default_tuning(), disturbance_time_constant_s=0.0, position_integral_per_s2=2.0)


def _stack(disturbance: str, tuning: Tuning) -> StackInMemory:
    model = preset("iris")
    if disturbance == "mass":
        model = model.scaled(mass_scale=1.1)
    elif disturbance == "thrust":
        model = model.scaled(thrust_scale=0.9)  # a sagging battery
    spec = VehicleSpec("vehicle1", model, np.zeros(3), 1, 14580, ("127.0.0.1", 14540), 14581, ("127.0.0.1", 14550))
    sim = Simulation([spec], SimSettings(uplink=LinkProfile(), downlink=LinkProfile(), seed=7), 0.0)
    return stack(GatewaySettings(shipped_vehicle("iris"), tuning, link_latency_s=0.0, mission_step_test=False), sim)


def _push(disturbance: str) -> np.ndarray | None:
    return np.array([0.1 * WEIGHT_N, 0.0, 0.0]) if disturbance == "side" else None


@pytest.mark.slow
@pytest.mark.parametrize("disturbance", ["mass", "thrust", "side"])
def test_taken_over_from_its_autopilots_hold_the_vehicle_neither_sags_nor_drifts(disturbance: str) -> None:
    """PX4's own position loop holds the vehicle (knowing its true weight, tilted against the
    push); 'start' takes it over from the thrust it reports, the observer primed with what
    balances that hover: nothing is left to learn from a sag."""
    s = _stack(disturbance, default_tuning())
    held = s.taken_over_from_hold(_push(disturbance))
    assert s.gateway.counters["engaged_from_autopilot_thrust"] == 1
    assert held.rms_3_10s_m < 0.002  # the goal; measured 0.9 mm (the hover noise floor)
    assert held.max_m < 0.01  # the goal; measured 1.8-2.6 mm (35-43 mm learnt from zero, below)


@pytest.mark.slow
def test_engaged_without_the_autopilots_thrust_the_observer_learns_a_tenth_of_the_weight_within_seconds() -> None:
    """Engaged from the believed hover thrust (ArduPilot does not say what it holds the vehicle
    with; another gateway's rate OFFBOARD leaves PX4's report stale): the vehicle sags before the
    first innovations, then the observer has it, where the position integral takes tens of seconds."""
    held = _stack("mass", default_tuning()).engaged_at_hover()
    assert held.rms_3_10s_m < 0.002  # measured 0.8 mm
    assert held.max_m <= 0.06  # measured 39 mm: the sag before the first innovations
    assert held.overshoot_m < 0.005  # measured 2.3 mm: a thrust scale learnt, not overshot


@pytest.mark.slow
def test_engaged_without_the_autopilots_thrust_against_a_steady_push_its_tilt_says_where_the_push_comes_from() -> None:
    """The push acts while the gateway holds the vehicle, tilted against it. Engaged afresh from
    the believed hover thrust, the observer's prior read from that tilt flies the first tick, so
    the vehicle stays where it is; from a zero prior that tick levels it into a 5 cm drift."""
    s = _stack("side", default_tuning())
    held = s.engaged_at_hover(_push("side"))
    assert s.gateway.counters["engaged_from_believed_hover"] == 1
    assert held.rms_3_10s_m < 0.002  # the goal; measured 0.8 mm
    assert held.max_m < 0.01  # the goal; measured 7.7 mm (52 mm from a zero prior)
    assert held.overshoot_m < 0.005  # measured 0.9 mm


@pytest.mark.slow
def test_the_position_integral_is_still_far_off_three_seconds_after_engaging() -> None:
    held = _stack("mass", INTEGRAL).engaged_at_hover()
    assert held.rms_3_10s_m > 0.015  # measured 30 mm
