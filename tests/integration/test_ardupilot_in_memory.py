"""The gateway flies an ArduCopter (vehicle_sim's ArduPilot personality) in memory: it prepares the
parameters its thrust needs, flies the figure-8 in GUIDED_NOGPS, and lets go when a pilot takes over."""

from __future__ import annotations

import numpy as np
import pytest

from gateway.autopilots import ARDUPILOT
from gateway.config import shipped_vehicle
from gateway.control.tuning import default_tuning
from gateway.core import GatewaySettings
from gateway.supervisor import State
from stack.in_memory import StackInMemory, stack
from tests.support.mav_peer import MavPeer
from vehicle_sim.autopilot.ardupilot import ArduCopterEndpoint, CopterMode
from vehicle_sim.model import preset
from vehicle_sim.sim import SimSettings, Simulation, VehicleSpec


def _stack(**params: float) -> StackInMemory:
    spec = VehicleSpec("vehicle1", preset("iris"), np.zeros(3), 1, 14580, ("127.0.0.1", 14540))
    settings = SimSettings(autopilot="ardupilot", params={"ARMING_CHECK": 0.0, **params}, seed=2)
    return stack(
        GatewaySettings(shipped_vehicle("iris"), default_tuning(), autopilot=ARDUPILOT),
        Simulation([spec], settings, 0.0),
    )


def _copter(s: StackInMemory) -> ArduCopterEndpoint:
    endpoint = s.sim.vehicles[0].endpoint
    assert isinstance(endpoint, ArduCopterEndpoint)
    return endpoint


def test_the_gateway_sets_what_its_thrust_needs_and_keeps_the_other_option_bits() -> None:
    s = _stack(GUID_OPTIONS=4.0)  # IgnorePilotYaw, set by the lab
    assert not s.gateway.session.prepared  # required parameters unconfirmed: the vehicle counts as not connected
    s.run(2.0)
    copter = _copter(s)
    assert copter.params["GUID_OPTIONS"] == 12.0 and copter.params["ATC_ANGLE_BOOST"] == 0.0
    assert s.gateway.session.prepared and s.gateway.status()["autopilot"] == "ardupilot"
    counters = s.gateway.session.counters
    assert counters["streams_requested"] == 2 and counters["param_set:GUID_OPTIONS"] == 1


@pytest.mark.slow
def test_the_figure_eight_in_guided_nogps_tracks_within_a_centimetre() -> None:
    s = _stack()
    s.take_off_and_hover()
    assert _copter(s).mode is CopterMode.GUIDED_NOGPS
    errors = s.figure_eight_errors(1)
    rms = float(np.sqrt(np.mean(errors**2)))
    assert rms < 0.01, rms


def test_a_pilot_taking_the_vehicle_into_another_mode_stops_the_gateway() -> None:
    s = _stack()
    s.take_off_and_hover()
    pilot = MavPeer(s.sim)
    pilot.command(176, 1, float(CopterMode.LAND), now=s.t)
    s.run(2.0)
    assert _copter(s).mode is CopterMode.LAND
    assert s.gateway.supervisor.state is State.STOPPED  # it never fights a vehicle that left its mode
    sent = s.gateway.session.counters["setpoints_sent"]
    s.run(1.0)
    assert s.gateway.session.counters["setpoints_sent"] == sent
