"""The simulated vehicle behaves like ArduCopter on the wire (docs/ardupilot-conformance.md), on a virtual clock."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from tests.support.mav_peer import Harness, MavPeer
from vehicle_sim.autopilot.ardupilot import ArduCopterEndpoint, CopterMode
from vehicle_sim.model import preset
from vehicle_sim.sim import SimSettings, Simulation, VehicleSpec

ARM, SET_MODE = mav.MAV_CMD_COMPONENT_ARM_DISARM, mav.MAV_CMD_DO_SET_MODE
ACCEPTED, FAILED = mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_FAILED
OFFBOARD_READY = {"ARMING_CHECK": 0.0, "GUID_OPTIONS": 8.0, "ATC_ANGLE_BOOST": 0.0}
"""What a lab sets for an off-board attitude-rate controller with no RC (and the gateway's profile checks)."""


def _h(position_estimate: bool = True, **params: float) -> Harness:
    spec = VehicleSpec("vehicle1", preset("iris"), np.zeros(3), 1, 14580, ("127.0.0.1", 14540))
    sim = Simulation(
        [spec], SimSettings(position_estimate=position_estimate, params=dict(params), autopilot="ardupilot"), 0.0
    )
    return Harness(sim, MavPeer(sim))


def _copter(h: Harness) -> ArduCopterEndpoint:
    endpoint = h.sim.vehicles[0].endpoint
    assert isinstance(endpoint, ArduCopterEndpoint)
    return endpoint


def _texts(h: Harness) -> list[str]:
    return [s.text for s in h.peer.of_type("STATUSTEXT")]


def test_heartbeat_is_an_arducopter_in_stabilize_and_nothing_streams_until_asked() -> None:
    h = _h()
    h.run(2.1)
    beat = h.last_heartbeat()
    assert (beat.type, beat.autopilot) == (mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert beat.custom_mode == CopterMode.STABILIZE and beat.base_mode == 81 and beat.system_status == 3
    assert {m.get_type() for m in h.peer.received} == {"HEARTBEAT"}
    c = h.peer.codec
    h.peer.send(c.request_data_stream_encode(1, 1, mav.MAV_DATA_STREAM_EXTRA1, 10, 1), h.t)
    h.peer.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 20_000, now=h.t)
    h.run(1.0)
    assert 9 <= len(h.peer.of_type("ATTITUDE")) <= 11
    assert 49 <= len(h.peer.of_type("ATTITUDE_QUATERNION")) <= 51


def test_arming_refusals_name_the_check_and_the_force_value_passes_the_prearm_checks_only() -> None:
    h = _h()
    h.run(0.2)
    h.peer.command(ARM, 1, now=h.t)
    h.run(0.2)
    assert h.acks(ARM) == [FAILED] and "PreArm: RC not found" in _texts(h)  # ARMING_CHECK 1: all, RC too
    h.peer.command(SET_MODE, 1, CopterMode.LAND, now=h.t)
    h.run(0.2)
    h.peer.command(ARM, 1, 2989, now=h.t)
    h.run(0.2)
    assert h.acks(ARM) == [FAILED, FAILED] and "Arm: Mode not armable" in _texts(h)
    h.peer.command(SET_MODE, 1, CopterMode.GUIDED_NOGPS, now=h.t)
    h.run(0.2)
    h.peer.command(ARM, 1, 2989, now=h.t)  # forced: past the pre-arm checks (PX4's force never is)
    h.run(0.2)
    assert h.acks(ARM)[-1] == ACCEPTED and _copter(h).armed
    h.run(1.0)
    assert h.last_heartbeat().base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED


def test_a_mode_that_needs_a_position_is_refused_without_one() -> None:
    h = _h(position_estimate=False, **OFFBOARD_READY)
    h.run(0.2)
    h.peer.command(SET_MODE, 1, CopterMode.GUIDED, now=h.t)
    h.peer.command(SET_MODE, 1, 99, now=h.t + 0.001)
    h.run(0.2)
    assert h.acks(SET_MODE) == [FAILED, FAILED]
    assert "Mode change to GUIDED failed: requires position" in _texts(h)
    h.peer.command(SET_MODE, 1, CopterMode.GUIDED_NOGPS, now=h.t)
    h.run(1.1)
    assert h.acks(SET_MODE)[-1] == ACCEPTED and h.last_heartbeat().custom_mode == CopterMode.GUIDED_NOGPS


def _flying(h: Harness, thrust: float) -> None:
    h.run(0.2)
    h.peer.command(SET_MODE, 1, CopterMode.GUIDED_NOGPS, now=h.t)
    h.run(0.2)
    h.peer.command(ARM, 1, now=h.t)
    h.run(0.2)
    assert h.acks(ARM) == [ACCEPTED]
    h.thrust = thrust


def test_thrust_as_thrust_flies_the_rates_and_the_guided_timeout_levels_and_holds_in_guided() -> None:
    h = _h(position_estimate=False, **OFFBOARD_READY)
    _flying(h, 0.85)
    h.run(2.0)
    assert h.sim.truth(0).position_ned_m[2] < -1.0  # thrust as thrust: it climbs
    h.thrust = None  # the stream stops
    h.run(2.5)
    copter = _copter(h)
    assert copter.counters["guided_timeouts"] == 0
    h.run(1.0)  # past GUID_TIMEOUT (3 s)
    assert copter.counters["guided_timeouts"] == 1
    h.run(3.0)
    truth = h.sim.truth(0)
    assert copter.mode is CopterMode.GUIDED_NOGPS and copter.armed  # no mode change, unlike PX4
    assert abs(truth.velocity_ned_m_s[2]) < 0.1 and abs(truth.rates_frd_rad_s).max() < 0.05  # level, holding


@pytest.mark.parametrize(("thrust", "climb"), [(0.5, 0.0), (0.7, 1.0), (0.3, -0.6)])
def test_by_default_thrust_is_a_climb_rate_scaled_by_the_wpnav_speeds(thrust: float, climb: float) -> None:
    h = _h(position_estimate=False, ARMING_CHECK=0.0)
    _flying(h, 0.9)
    h.run(3.0)  # off the ground at the full 2.0 m/s climb
    h.thrust = thrust
    h.run(2.0)
    assert -h.sim.truth(0).velocity_ned_m_s[2] == pytest.approx(climb, abs=0.1)


def test_parameters_travel_c_cast_and_the_version_says_so() -> None:
    h = _h()
    h.run(0.1)
    c = h.peer.codec
    h.peer.send(c.param_set_encode(1, 1, b"GUID_OPTIONS", 8.0, mav.MAV_PARAM_TYPE_INT32), h.t)
    h.peer.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION, now=h.t)
    h.run(0.1)
    (echo,) = h.peer.of_type("PARAM_VALUE")
    assert (echo.param_id, echo.param_value, echo.param_type) == ("GUID_OPTIONS", 8.0, mav.MAV_PARAM_TYPE_INT32)
    (version,) = h.peer.of_type("AUTOPILOT_VERSION")
    assert version.capabilities & mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    assert not version.capabilities & mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert version.flight_sw_version >> 16 == (4 << 8) | 5  # 4.5


def test_disarming_in_the_air_needs_the_force_value() -> None:
    h = _h(position_estimate=False, **OFFBOARD_READY)
    _flying(h, 0.85)
    h.run(1.5)
    h.peer.command(ARM, 0, now=h.t)
    h.run(0.1)
    assert h.acks(ARM)[-1] == FAILED and _copter(h).armed
    h.peer.command(ARM, 0, 21196, now=h.t)
    h.run(0.1)
    assert h.acks(ARM)[-1] == ACCEPTED and not _copter(h).armed


def test_setpoints_outside_guided_are_ignored_and_the_gcs_failsafe_hears_only_sysid_mygcs() -> None:
    h = _h(FS_GCS_ENABLE=1.0, ARMING_CHECK=0.0)
    h.run(0.2)
    h.peer.rates(0.0, 0.0, 0.0, 0.9, h.t)
    h.run(0.1)
    assert _copter(h).counters["setpoints_outside_guided"] == 1
    _flying(h, 0.85)
    h.run(6.0)  # the peer is sysid 245, not SYSID_MYGCS (255): its heartbeats do not count
    assert _copter(h).mode is CopterMode.RTL and "GCS Failsafe" in _texts(h)
