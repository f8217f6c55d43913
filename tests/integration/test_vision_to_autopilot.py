"""External vision from the gateway is what gives an indoor PX4 its position estimate, so its
offboard-loss failsafe can hold (docs/gateway.md, "External vision to the autopilot")."""

from __future__ import annotations

import numpy as np
import pytest

from gateway.config import shipped_vehicle
from gateway.control.tuning import default_tuning
from gateway.core import GatewaySettings
from gateway.supervisor import State
from stack.in_memory import StackInMemory, stack
from tests.support.mav_peer import px4_of
from vehicle_sim.autopilot.px4_modes import Mode
from vehicle_sim.model import preset
from vehicle_sim.sim import SimSettings, Simulation, VehicleSpec

INDOOR_EV = {"EKF2_EV_CTRL": 3.0, "COM_OBL_RC_ACT": 5.0}
"""No GPS; EKF2 fuses external-vision position (bits 0, 1); Hold on offboard loss."""


def _indoor_stack(vision_hz: float) -> StackInMemory:
    spec = VehicleSpec("vehicle1", preset("iris"), np.zeros(3), 1, 14580, ("127.0.0.1", 14540))
    sim = Simulation([spec], SimSettings(position_estimate=False, params=INDOOR_EV, seed=2), 0.0)
    return stack(GatewaySettings(shipped_vehicle("iris"), default_tuning(), vision_hz=vision_hz), sim)


@pytest.mark.parametrize("vision_hz", [30.0, 0.0])
def test_the_autopilot_has_a_position_estimate_exactly_when_the_gateway_forwards_vision(vision_hz: float) -> None:
    s = _indoor_stack(vision_hz)
    s.run(2.0)
    endpoint = px4_of(s.sim)
    assert endpoint.position_estimate is (vision_hz > 0)
    assert abs(endpoint.counters["odometry_accepted"] - 2 * vision_hz) <= 3


def test_when_the_gateway_stops_streaming_setpoints_the_indoor_vehicle_holds_on_its_vision(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    s = _indoor_stack(30.0)
    s.take_off_and_hover()
    hover = s.sim.truth(0).position_ned_m.copy()

    def broken(*args: object, **kwargs: object) -> None:
        raise FloatingPointError("injected: the control law fails")

    monkeypatch.setattr(s.gateway.controller.law, "update", broken)
    s.run(4.0)
    assert s.gateway.supervisor.state is State.STOPPED  # no setpoints since the fault
    endpoint = px4_of(s.sim)
    assert endpoint.effective is Mode.HOLD and endpoint.position_estimate
    assert np.linalg.norm(s.sim.truth(0).position_ned_m - hover) < 0.3  # held near where it was
