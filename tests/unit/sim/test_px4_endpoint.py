"""The simulated vehicle behaves like PX4 on the wire (px4-conformance.md section 10), on a virtual clock."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mav

from tests.support.mav_peer import Harness, MavPeer, px4_of
from vehicle_sim.autopilot.demand import DemandKind
from vehicle_sim.autopilot.endpoint import float_bytes_as_int, int_as_float_bytes
from vehicle_sim.autopilot.px4_modes import Mode
from vehicle_sim.flight_control import thrust_norm_for
from vehicle_sim.model import preset
from vehicle_sim.sim import SimSettings, Simulation, VehicleSpec

ARM, SET_MODE = mav.MAV_CMD_COMPONENT_ARM_DISARM, mav.MAV_CMD_DO_SET_MODE
ACCEPTED, TEMP_REJECTED, UNSUPPORTED = 0, 1, 3


def _harness(position_estimate: bool = True, **params: float) -> Harness:
    spec = VehicleSpec("vehicle1", preset("iris"), np.zeros(3), 1, 14580, ("127.0.0.1", 14540))
    sim = Simulation([spec], SimSettings(position_estimate=position_estimate, params=dict(params)), 0.0)
    return Harness(sim, MavPeer(sim))


def _offboard_armed(h: Harness, thrust: float = 0.3) -> None:
    h.thrust = thrust
    h.run(0.5)
    h.peer.command(SET_MODE, 1, 6, 0, now=h.t)
    h.run(0.2)
    h.peer.command(ARM, 1, now=h.t)
    h.run(0.2)
    assert h.acks(ARM)[-1] == ACCEPTED


def test_heartbeat_identity_rate_and_mode_encoding() -> None:
    h = _harness()
    h.run(3.0)
    beats = h.peer.of_type("HEARTBEAT")
    assert len(beats) == 4  # at t = 0, 1, 2 and 3 s
    hb = beats[-1]
    assert (hb.type, hb.autopilot, hb.get_srcSystem(), hb.get_srcComponent()) == (2, 12, 1, 1)
    assert hb.base_mode == 81 and hb.custom_mode == Mode.POSCTL.custom_mode == 196608 and hb.system_status == 3


def test_arming_in_offboard_needs_the_offboard_signal_and_force_does_not_help() -> None:
    h = _harness()
    h.run(0.2)
    h.peer.command(SET_MODE, 1, 6, 0, now=h.t)  # accepted while disarmed, with no setpoints
    h.run(0.2)
    assert h.acks(SET_MODE) == [ACCEPTED]
    h.peer.command(ARM, 1, 21196, now=h.t)
    h.run(0.2)
    assert h.acks(ARM) == [TEMP_REJECTED]
    assert any("No offboard signal" in s.text for s in h.peer.of_type("STATUSTEXT"))
    h.thrust = 0.3
    h.run(0.3)
    h.peer.command(ARM, 1, now=h.t)
    h.run(1.2)
    assert h.acks(ARM)[-1] == ACCEPTED
    hb = h.last_heartbeat()
    assert hb.base_mode == 129 and hb.custom_mode == Mode.OFFBOARD.custom_mode and hb.system_status == 4


def test_arming_in_the_boot_mode_without_rc_is_accepted_then_offboard_starts_as_mavsdk_does_it() -> None:
    """PX4 SITL (COM_RC_IN_MODE 1, no joystick): manual control is optional for arming, so MAVSDK's
    offboard examples arm in POSCTL, send a setpoint, then switch to OFFBOARD."""
    h = _harness()
    h.run(1.1)
    h.peer.command(ARM, 1, now=h.t)
    h.run(1.1)
    assert h.acks(ARM) == [ACCEPTED]
    hb = h.last_heartbeat()
    assert hb.base_mode == 209 and hb.custom_mode == Mode.POSCTL.custom_mode and hb.system_status == 4
    assert h.sim.truth(0).position_ned_m[2] == pytest.approx(0.0, abs=0.01)  # centred sticks: it stays put
    h.thrust = 0.3  # the initial setpoint, then offboard.start()
    h.run(0.2)
    h.peer.command(SET_MODE, 129, 6, 0, now=h.t)
    h.run(1.1)
    assert h.acks(SET_MODE) == [ACCEPTED]
    assert h.last_heartbeat().custom_mode == Mode.OFFBOARD.custom_mode


def test_armed_in_the_boot_mode_without_taking_off_it_disarms_itself_after_com_disarm_prflt() -> None:
    h = _harness()
    h.run(0.2)
    h.peer.command(ARM, 1, now=h.t)
    h.run(9.5)
    assert px4_of(h.sim).armed
    h.run(1.0)
    assert not px4_of(h.sim).armed


def test_exactly_one_ack_per_command_and_set_mode_message_acks_176() -> None:
    h = _harness()
    h.run(0.2)
    h.peer.command(SET_MODE, 1, 4, 3, now=h.t)
    h.peer.send(h.peer.codec.set_mode_encode(1, 1, (6 << 16)), h.t)
    h.run(1.2)
    assert h.acks(SET_MODE) == [ACCEPTED, ACCEPTED]
    assert h.last_heartbeat().custom_mode == Mode.OFFBOARD.custom_mode


def test_unsupported_auto_sub_mode_and_missing_custom_flag_are_rejected() -> None:
    h = _harness()
    h.run(0.1)
    h.peer.command(SET_MODE, 1, 4, 1, now=h.t)  # AUTO.READY
    h.peer.command(SET_MODE, 0, 6, 0, now=h.t)  # no custom-mode flag
    h.peer.command(mav.MAV_CMD_DO_SET_HOME, 1, now=h.t)
    h.run(0.2)
    assert h.acks(SET_MODE) == [TEMP_REJECTED, TEMP_REJECTED]
    assert h.acks(mav.MAV_CMD_DO_SET_HOME) == [UNSUPPORTED]


def test_commands_for_others_and_from_its_own_id_get_no_ack() -> None:
    h = _harness()
    h.run(0.1)
    h.peer.command(ARM, 1, now=h.t, target=7)
    own = MavPeer(h.sim, sysid=1, compid=1)
    own.command(ARM, 1, now=h.t)
    h.peer.send(h.peer.codec.command_long_encode(1, 55, ARM, 0, 1, 0, 0, 0, 0, 0, 0), h.t)  # component 55
    h.run(0.3)
    assert h.peer.of_type("COMMAND_ACK") == []
    counters = px4_of(h.sim).counters
    assert counters["commands_not_for_us"] == 2 and counters["dropped_own_id"] == 1


def test_invalid_arm_parameter_gets_no_ack() -> None:
    h = _harness()
    h.run(0.1)
    h.peer.command(ARM, 0.5 + 1.2, now=h.t)
    h.run(0.2)
    assert h.acks(ARM) == []


def test_offboard_loss_failsafe_timing_status_and_resume() -> None:
    h = _harness()
    _offboard_armed(h, thrust=0.85)
    h.run(2.0)
    h.thrust = None
    stopped = h.t
    h.run(3.0)
    modes = [(hb.custom_mode, hb.system_status) for hb in h.peer.of_type("HEARTBEAT")]
    assert (Mode.HOLD.custom_mode, 5) in modes  # COM_OBL_RC_ACT 0 without RC: NAV_RCL_ACT Return, after a 5 s Hold
    endpoint = px4_of(h.sim)
    assert endpoint.failsafe_since_s == pytest.approx(stopped - 0.05 + 1.0, abs=0.06)
    h.run(4.0)
    assert h.last_heartbeat().custom_mode == Mode.RTL.custom_mode
    h.thrust = 0.7
    h.run(1.2)
    assert h.last_heartbeat().custom_mode == Mode.OFFBOARD.custom_mode and h.last_heartbeat().system_status == 4


def test_offboard_loss_on_the_ground_does_not_take_off_for_rtl_and_auto_disarms() -> None:
    """CI's 60% loss case: armed in OFFBOARD on the pad, the gateway gave up arming and stopped
    streaming. PX4 holds, then enters RTL, which it does not fly from the ground; the preflight
    auto-disarm (COM_DISARM_PRFLT 10 s) takes the vehicle. The simulator used to climb to 60 m."""
    h = _harness()
    _offboard_armed(h, thrust=0.05)
    h.thrust = None
    h.run(7.0)
    endpoint = px4_of(h.sim)
    assert endpoint.effective is Mode.RTL
    assert any("already landed" in s.text for s in h.peer.of_type("STATUSTEXT"))
    assert h.sim.truth(0).position_ned_m[2] == pytest.approx(0.0, abs=1e-6) and h.sim.truth(0).armed
    h.run(4.0)
    truth = h.sim.truth(0)
    assert not truth.armed and truth.position_ned_m[2] == pytest.approx(0.0, abs=1e-6)
    assert endpoint.counters["auto_disarm_preflight"] == 1


def test_without_a_position_estimate_the_failsafe_descends_and_lands() -> None:
    h = _harness(position_estimate=False)
    _offboard_armed(h, thrust=0.78)
    h.run(1.0)
    h.thrust = None
    h.run(2.5)
    assert px4_of(h.sim).effective is Mode.DESCEND
    assert h.last_heartbeat().custom_mode == Mode.LAND.custom_mode  # DESCEND is reported as AUTO.LAND
    h.run(15.0)
    assert h.sim.truth(0).landed and not px4_of(h.sim).armed  # landed, then auto-disarmed


def test_disarm_is_refused_in_the_air_but_kill_works() -> None:
    h = _harness()
    _offboard_armed(h, thrust=0.85)
    h.run(1.5)
    h.peer.command(ARM, 0, now=h.t)
    h.run(0.2)
    assert h.acks(ARM)[-1] == TEMP_REJECTED
    h.peer.command(ARM, 0, 21196, now=h.t)
    h.run(0.2)
    assert h.acks(ARM)[-1] == ACCEPTED
    assert not px4_of(h.sim).armed
    h.run(1.1)
    assert h.last_heartbeat().system_status == mav.MAV_STATE_FLIGHT_TERMINATION


def test_auto_disarm_ten_seconds_after_arming_without_takeoff() -> None:
    h = _harness()
    _offboard_armed(h, thrust=0.1)
    h.run(9.0)
    assert px4_of(h.sim).armed
    h.run(1.5)
    assert not px4_of(h.sim).armed


def test_setpoint_mask_rules() -> None:
    h = _harness()
    h.run(0.1)
    endpoint = px4_of(h.sim)
    h.peer.rates(0, 0, 0.5, 0.5, h.t, mask=128 | 1 | 2)  # yaw rate only: not an offboard signal
    h.run(0.1)
    assert endpoint.counters["setpoints_without_control"] == 1 and endpoint.last_setpoint is None
    h.peer.rates(0.1, 0.2, 0.3, 0.5, h.t, mask=128 | 4)  # roll and pitch rates, yaw ignored
    h.run(0.1)
    assert endpoint.last_setpoint is not None
    np.testing.assert_allclose(
        endpoint.last_setpoint.rates_frd_rad_s, [0.1, 0.2, 0.0], rtol=1e-6
    )  # float32 on the wire
    h.peer.rates(0.0, 0.0, 0.0, 0.9, h.t, mask=128 | 64)  # throttle ignored: keeps the last thrust
    h.run(0.1)
    assert endpoint.last_setpoint.thrust_norm == pytest.approx(0.5)
    h.peer.send(h.peer.codec.set_attitude_target_encode(0, 1, 1, 7, [1.0, 0, 0, 0], 0, 0, 0, 0.4), h.t)  # attitude
    h.run(0.1)
    assert endpoint.last_setpoint.kind is DemandKind.ATTITUDE
    assert endpoint.demand(h.t).kind is DemandKind.OFF  # disarmed: nothing is flown, whatever the stream


def test_setpoints_are_flown_only_in_offboard() -> None:
    h = _harness()
    _offboard_armed(h, thrust=0.85)
    h.run(1.0)
    h.peer.command(SET_MODE, 1, 4, 3, now=h.t)  # Hold, while the stream still says climb
    h.run(3.0)
    v = h.sim.truth(0).velocity_ned_m_s
    assert abs(v[2]) < 0.3


def test_attitude_target_reports_the_hold_loops_thrust_fresh_and_goes_stale_in_rate_offboard() -> None:
    """PX4's ATTITUDE_TARGET (px4-conformance.md 4.3): the last attitude setpoint's thrust, stamped
    when it was flown; its own position loop makes one each step, a rate setpoint none."""
    h = _harness()
    _offboard_armed(h, thrust=0.8)
    h.run(1.5)
    stale = h.peer.of_type("ATTITUDE_TARGET")[-1]
    assert stale.thrust == 0.0 and stale.time_boot_ms == 0  # no attitude setpoint since boot in OFFBOARD
    h.peer.command(SET_MODE, 1, 4, 3, now=h.t)  # Hold: PX4's position loop holds it
    h.run(4.0)
    target, now_ms = h.peer.of_type("ATTITUDE_TARGET")[-1], h.peer.of_type("ATTITUDE_QUATERNION")[-1].time_boot_ms
    model = h.sim.vehicles[0].spec.model
    hover = thrust_norm_for(model, model.mass_kg * model.gravity_m_s2)
    assert 0 <= now_ms - target.time_boot_ms <= 100
    assert target.thrust == pytest.approx(hover, rel=0.05)
    h.peer.command(SET_MODE, 1, 6, 0, now=h.t)  # back to rate OFFBOARD: the stamp stands still
    h.run(2.0)
    after = h.peer.of_type("ATTITUDE_TARGET")[-1]
    assert h.last_heartbeat().custom_mode == Mode.OFFBOARD.custom_mode
    assert h.peer.of_type("ATTITUDE_QUATERNION")[-1].time_boot_ms - after.time_boot_ms > 1500


def test_message_interval_request_message_and_autopilot_version() -> None:
    h = _harness()
    h.run(0.1)
    h.peer.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, 200_000, now=h.t)
    h.peer.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION, now=h.t)
    h.run(0.1)
    before = len(h.peer.of_type("ATTITUDE"))
    h.run(2.0)
    assert 9 <= len(h.peer.of_type("ATTITUDE")) - before <= 11  # 5 Hz
    assert h.acks(mav.MAV_CMD_SET_MESSAGE_INTERVAL) == [ACCEPTED] and h.acks(mav.MAV_CMD_REQUEST_MESSAGE) == [ACCEPTED]
    version = h.peer.of_type("AUTOPILOT_VERSION")[0]
    assert version.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert version.capabilities & mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    h.peer.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, -1, now=h.t)
    h.run(0.1)
    before = len(h.peer.of_type("ATTITUDE"))
    h.run(1.0)
    assert len(h.peer.of_type("ATTITUDE")) == before


def test_default_onboard_stream_rates() -> None:
    h = _harness()
    h.run(2.0)
    counts = {
        kind: len(h.peer.of_type(kind)) / 2.0
        for kind in ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "EXTENDED_SYS_STATE", "HOME_POSITION")
    }
    assert counts["ATTITUDE"] == pytest.approx(100, rel=0.05)
    assert counts["ATTITUDE_QUATERNION"] == pytest.approx(50, rel=0.05)
    assert counts["LOCAL_POSITION_NED"] == pytest.approx(30, rel=0.05)
    assert counts["EXTENDED_SYS_STATE"] == pytest.approx(5, rel=0.1)
    assert h.peer.of_type("EXTENDED_SYS_STATE")[-1].landed_state == mav.MAV_LANDED_STATE_ON_GROUND


def test_params_timesync_ping_and_mission_list() -> None:
    h = _harness()
    h.run(0.1)
    c = h.peer.codec
    h.peer.send(c.param_request_list_encode(1, 1), h.t)
    h.peer.send(c.param_set_encode(1, 1, b"COM_OF_LOSS_T", 2.5, mav.MAV_PARAM_TYPE_REAL32), h.t)
    h.peer.send(c.timesync_encode(0, 123456), h.t)
    h.peer.send(c.ping_encode(99, 7, 0, 0), h.t)
    h.peer.send(c.mission_request_list_encode(1, 1, 0), h.t)
    h.run(0.1)
    values = {p.param_id: p for p in h.peer.of_type("PARAM_VALUE")}
    assert values["COM_OF_LOSS_T"].param_value == pytest.approx(2.5)
    assert values["NAV_RCL_ACT"].param_type == mav.MAV_PARAM_TYPE_INT32
    assert float_bytes_as_int(values["NAV_RCL_ACT"].param_value) == 2  # byte-wise, as PX4 advertises
    assert float_bytes_as_int(values["COM_OBL_RC_ACT"].param_value) == 0
    assert px4_of(h.sim).params["COM_OF_LOSS_T"] == 2.5
    assert any(t.ts1 == 123456 and t.tc1 > 0 for t in h.peer.of_type("TIMESYNC"))
    assert any(p.seq == 7 and p.target_system == 245 for p in h.peer.of_type("PING"))
    assert h.peer.of_type("MISSION_COUNT")[0].count == 0


def test_integer_parameters_travel_bytewise_and_a_mistyped_set_is_answered_with_the_kept_value() -> None:
    h = _harness()
    h.run(0.1)
    c = h.peer.codec
    h.peer.send(c.param_set_encode(1, 1, b"NAV_DLL_ACT", int_as_float_bytes(3), mav.MAV_PARAM_TYPE_INT32), h.t)
    h.run(0.1)
    echo = h.peer.of_type("PARAM_VALUE")[-1]
    assert echo.param_id == "NAV_DLL_ACT" and float_bytes_as_int(echo.param_value) == 3
    assert px4_of(h.sim).params["NAV_DLL_ACT"] == 3
    # A C-cast 1.0 is the int 1065353216 byte-wise: PX4 would store those bytes; refuse it instead.
    h.peer.send(c.param_set_encode(1, 1, b"NAV_DLL_ACT", 1.0, mav.MAV_PARAM_TYPE_REAL32), h.t)
    h.run(0.1)
    echo = h.peer.of_type("PARAM_VALUE")[-1]
    assert echo.param_id == "NAV_DLL_ACT" and float_bytes_as_int(echo.param_value) == 3
    endpoint = px4_of(h.sim)
    assert endpoint.params["NAV_DLL_ACT"] == 3 and endpoint.counters["param_set_type_mismatch"] == 1
    # The byte-wise image of an integer may be a NaN float: still an integer, still taken.
    nan_image = 0x7FC00001
    assert math.isnan(int_as_float_bytes(nan_image))
    h.peer.send(c.param_set_encode(1, 1, b"MAV_TYPE", int_as_float_bytes(nan_image), mav.MAV_PARAM_TYPE_INT32), h.t)
    h.run(0.1)
    assert endpoint.params["MAV_TYPE"] == nan_image


def test_only_implemented_services_are_advertised_and_the_rest_are_refused_at_once() -> None:
    h = _harness()
    h.run(0.1)
    c = h.peer.codec
    h.peer.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION, now=h.t)
    ftp_open = bytearray(251)
    ftp_open[0:2] = (41).to_bytes(2, "little")
    ftp_open[3] = 4  # OpenFileRO
    h.peer.send(c.file_transfer_protocol_encode(0, 1, 1, list(ftp_open)), h.t)
    h.peer.send(c.mission_count_encode(1, 1, 3, mav.MAV_MISSION_TYPE_MISSION), h.t)
    h.run(0.1)
    (version,) = h.peer.of_type("AUTOPILOT_VERSION")
    caps = version.capabilities
    assert caps & mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE and caps & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    for missing in ("FTP", "SET_POSITION_TARGET_LOCAL_NED", "FLIGHT_TERMINATION", "PARAM_ENCODE_C_CAST"):
        assert not caps & getattr(mav, f"MAV_PROTOCOL_CAPABILITY_{missing}"), missing
    (nak,) = h.peer.of_type("FILE_TRANSFER_PROTOCOL")
    payload = bytes(nak.payload)
    assert int.from_bytes(payload[0:2], "little") == 42 and payload[3] == 129 and payload[5] == 4 and payload[12] == 7
    (ack,) = h.peer.of_type("MISSION_ACK")
    assert ack.type == mav.MAV_MISSION_NO_SPACE and (ack.target_system, ack.target_component) == (245, 190)


def test_first_datagram_fixes_the_partner() -> None:
    h = _harness()
    h.run(1.0)  # the peer's first heartbeat goes out at t = 1 s
    endpoint = px4_of(h.sim)
    assert endpoint.links[0].partner == ("127.0.0.1", 14540)
    h.sim.receive_datagram(
        0, 0, bytes(h.peer.codec.heartbeat_encode(6, 8, 0, 0, 0).pack(h.peer.codec)), ("127.0.0.1", 40000), h.t
    )
    h.run(0.1)
    assert endpoint.links[0].partner == ("127.0.0.1", 14540)


@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=300))
def test_garbage_never_raises_and_is_counted(data: bytes) -> None:
    spec = VehicleSpec("vehicle1", preset("iris"), np.zeros(3), 1, 14580, ("127.0.0.1", 14540))
    sim = Simulation([spec], SimSettings(), 0.0)
    sim.receive_datagram(0, 0, b"\xfd" + data, ("127.0.0.1", 14540), 0.0)
    sim.receive_datagram(0, 0, data, ("127.0.0.1", 14540), 0.0)
    sim.advance(0.01)
    sim.datagrams_to_send(0.01)
    counters = sim.vehicles[0].endpoint.counters
    assert counters["datagrams_in"] + counters["bad_datagrams"] == 2  # parsed, or refused unparsed


def test_gcs_loss_does_nothing_by_default_and_lands_when_configured() -> None:
    quiet = _harness()
    _offboard_armed(quiet, thrust=0.75)
    quiet.heartbeats = False
    quiet.run(11.0)
    assert px4_of(quiet.sim).effective is Mode.OFFBOARD  # NAV_DLL_ACT = 0: disabled
    strict = _harness(NAV_DLL_ACT=3.0)
    strict.thrust = 0.3
    strict.run(0.3)
    strict.peer.command(SET_MODE, 1, 6, 0, now=strict.t)
    strict.peer.command(ARM, 1, now=strict.t)
    strict.run(0.1)  # before the harness' first GCS heartbeat at t = 1 s
    assert strict.acks(ARM) == [TEMP_REJECTED]
    assert any("No connection to the GCS" in s.text for s in strict.peer.of_type("STATUSTEXT"))
    strict.run(0.7)
    _offboard_armed(strict, thrust=0.75)
    strict.heartbeats = False
    strict.run(11.0)
    assert px4_of(strict.sim).effective is Mode.LAND
    assert any("no connection to the GCS" in s.text for s in strict.peer.of_type("STATUSTEXT"))


def _stream_odometry(h: Harness, seconds: float, estimator_type: int) -> None:
    """Mocap as ODOMETRY at 20 Hz (pose frame LOCAL_FRD), from the truth, while time runs."""
    for _ in range(round(seconds / 0.05)):
        p = h.sim.truth(0).position_ned_m
        q = h.sim.truth(0).q_wxyz
        nan21 = [float("nan")] + [0.0] * 20
        msg = h.peer.codec.odometry_encode(
            0,
            20,
            12,
            *p,
            list(q),
            float("nan"),
            float("nan"),
            float("nan"),
            0.0,
            0.0,
            0.0,
            nan21,
            nan21,
            0,
            estimator_type,
            100,
        )
        h.peer.send(msg, h.t)
        h.run(0.05)


@pytest.mark.parametrize(("estimator_type", "expected"), [(2, Mode.HOLD), (6, Mode.DESCEND)])
def test_external_vision_gives_a_position_estimate_only_for_fused_estimator_types(
    estimator_type: int, expected: Mode
) -> None:
    """EKF2 fuses ODOMETRY of estimator type 0-3 (with EKF2_EV_CTRL set); MOCAP (6) it ignores."""
    h = _harness(position_estimate=False, EKF2_EV_CTRL=3.0)
    _offboard_armed(h, thrust=0.75)
    _stream_odometry(h, 1.0, estimator_type)
    h.thrust = None
    _stream_odometry(h, 1.5, estimator_type)
    assert px4_of(h.sim).effective is expected


def test_the_vehicle_reports_who_streamed_setpoints_in_the_last_second_and_counts_overlaps() -> None:
    h = _harness()
    other = MavPeer(h.sim, sysid=200, compid=191)  # a second gateway
    endpoint = px4_of(h.sim)
    h.thrust = 0.3
    h.run(1.0)
    assert endpoint.setpoint_sources(h.t) == [(245, 190)]
    assert endpoint.counters["setpoint_sources_concurrent"] == 0
    other.rates(0.0, 0.0, 0.0, 0.3, h.t)
    h.run(0.1)
    assert set(endpoint.setpoint_sources(h.t)) == {(245, 190), (200, 191)}
    assert endpoint.counters["setpoint_sources_concurrent"] > 0 and endpoint.counters["setpoint_sources_max"] == 2
    assert endpoint.counters["setpoint_source_switches"] == 2  # to the other and back
    h.run(1.1)  # the second one said nothing more: forgotten after a second
    assert endpoint.setpoint_sources(h.t) == [(245, 190)]
    h.thrust = None  # a clean handover: one stops, the other streams
    for _ in range(10):
        other.rates(0.0, 0.0, 0.0, 0.3, h.t)
        h.run(0.05)
    assert endpoint.counters["setpoint_source_switches"] == 3
    handover = endpoint.setpoint_handovers[-1]
    assert handover[1:3] == ((245, 190), (200, 191)) and 0.0 < handover[3] < 0.1  # the harness stopped just before
