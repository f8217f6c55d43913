"""The gateway's MAVLink session against the simulated vehicle, joined in memory on a virtual clock."""

from __future__ import annotations

import inspect
import math
from collections import Counter

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from gateway.autopilots import ARDUPILOT, ATTITUDE_STREAM_HZ, PX4, AutopilotProfile
from gateway.mavlink_session import (
    HANDLED_MESSAGES,
    HOLD,
    OFFBOARD,
    VEHICLE_TIMEOUT_S,
    ArmedChanged,
    CommandAcked,
    CommandFailed,
    Event,
    MavlinkSession,
    ModeConfirmed,
    StatusText,
    VehicleConnected,
    VehicleLost,
    VehicleReady,
    VehicleRestarted,
)
from mhg_common.mavlink_frames import split_frames
from vehicle_sim.link import LinkProfile
from vehicle_sim.model import preset
from vehicle_sim.sim import OFFBOARD_LINK, SimSettings, Simulation, VehicleSpec

GATEWAY_ADDR = ("127.0.0.1", 14540)


class Loop:
    """Steps vehicle and session together in 5 ms ticks; the session's setpoint stream is optional."""

    def __init__(
        self,
        settings: SimSettings | None = None,
        uplink_rate_hz: float = 0.0,
        trim_telemetry: bool = True,
        autopilot: AutopilotProfile = PX4,
    ) -> None:
        spec = VehicleSpec("vehicle1", preset("iris"), np.zeros(3), 1, 14580, GATEWAY_ADDR)
        self.sim = Simulation([spec], settings or SimSettings(), 0.0)
        self.session = MavlinkSession(
            1, 0.0, uplink_rate_hz=uplink_rate_hz, trim_telemetry=trim_telemetry, autopilot=autopilot
        )
        self.received: Counter[int] = Counter()  # frames delivered to the gateway, by message id
        self.t = 0.0
        self.thrust: float | None = None
        self.deliver_to_gateway = True
        self.drop_heartbeats = False
        self.events: list[Event] = []

    def run(self, seconds: float) -> None:
        end = self.t + seconds
        while self.t < end - 1e-9:
            self.t = round(self.t + 0.005, 6)
            self.sim.advance(self.t)
            if self.thrust is not None and round(self.t * 1000) % 50 == 0:
                self.session.send_rates((0.0, 0.0, 0.0), self.thrust, self.t)
            if self.t >= self.session.get_timer():
                self.session.handle_timer(self.t)
            for data in self.session.datagrams_to_send(self.t):
                self.sim.receive_datagram(0, OFFBOARD_LINK, data, GATEWAY_ADDR, self.t)
            for _, link, data, _ in self.sim.datagrams_to_send(self.t):
                heartbeat = data[0] == 0xFD and data[7:10] == b"\x00\x00\x00"  # MAVLink 2, message id 0
                if link == OFFBOARD_LINK and self.deliver_to_gateway and not (self.drop_heartbeats and heartbeat):
                    self.received.update(f.msgid for f in split_frames(data) or [])
                    self.session.receive_datagram(data, self.t)
            while (event := self.session.next_event()) is not None:
                self.events.append(event)

    def of(self, kind: type) -> list[Event]:
        return [e for e in self.events if isinstance(e, kind)]


def test_connect_stream_confirm_offboard_arm_and_climb() -> None:
    loop = Loop()
    loop.run(1.2)
    assert loop.of(VehicleConnected) == [VehicleConnected(1)]
    loop.thrust = 0.4  # stream first, the PX4 way
    loop.run(0.5)
    loop.session.request_mode(*OFFBOARD, loop.t)
    loop.run(1.2)
    assert CommandAcked(176, 0) in loop.events
    assert ModeConfirmed(*OFFBOARD) in loop.events  # from the heartbeat, not the ACK
    loop.session.arm(loop.t)
    loop.run(1.2)
    assert CommandAcked(400, 0) in loop.events and ArmedChanged(True) in loop.events
    loop.thrust = 0.85
    loop.run(2.0)
    assert loop.sim.truth(0).position_ned_m[2] < -1.0


def test_refused_arming_reports_the_ack_and_the_reason() -> None:
    loop = Loop()
    loop.run(1.2)
    loop.session.request_mode(*OFFBOARD, loop.t)  # accepted while disarmed; no setpoint is streaming
    loop.run(1.2)
    loop.session.arm(loop.t)
    loop.run(0.5)
    assert CommandAcked(400, 1) in loop.events
    assert any(isinstance(e, StatusText) and "No offboard signal" in e.text for e in loop.events)


def test_lost_acks_are_retried_then_reported() -> None:
    loop = Loop(SimSettings(downlink=LinkProfile(loss=1.0)))
    loop.run(0.1)
    loop.session.request_mode(*HOLD, loop.t)
    loop.run(2.5)
    assert loop.of(CommandFailed) == [CommandFailed(176, 4)]  # the first send and 3 retries
    assert loop.session.counters["commands_sent"] == 4


def test_a_silent_vehicle_is_detected_after_the_vehicle_timeout() -> None:
    loop = Loop()
    loop.run(1.5)
    loop.deliver_to_gateway = False
    quiet_from = loop.t
    loop.run(4.0)
    lost = [e for e in loop.events if isinstance(e, VehicleLost)]
    assert len(lost) == 1 and not loop.session.connected
    assert VEHICLE_TIMEOUT_S <= lost[0].silent_s <= VEHICLE_TIMEOUT_S + 0.01  # the first tick after it
    assert quiet_from - 0.05 <= loop.session.last_heard_s <= quiet_from


def test_a_vehicle_whose_heartbeats_are_lost_but_whose_telemetry_arrives_stays_connected() -> None:
    loop = Loop()
    loop.run(1.5)
    loop.drop_heartbeats = True  # the radio loses every HEARTBEAT; attitude, status etc. still arrive
    loop.run(6.0)
    assert loop.session.connected and not loop.of(VehicleLost)
    assert loop.t - loop.session.last_heartbeat_s > 5.0


def test_the_gateway_speaks_as_the_identity_it_is_given() -> None:
    loop = Loop()
    loop.session = MavlinkSession(
        1, 0.0, own_sysid=42, own_compid=196, own_type=mav.MAV_TYPE_ONBOARD_CONTROLLER, trim_telemetry=False
    )
    first = MavlinkSession(1, 0.0, own_sysid=42, own_compid=196, own_type=mav.MAV_TYPE_ONBOARD_CONTROLLER)
    first.handle_timer(0.0)
    sent = mav.MAVLink(None).parse_buffer(b"".join(first.datagrams_to_send(0.0))) or []
    (beat,) = [m for m in sent if m.get_type() == "HEARTBEAT"]
    assert beat.type == mav.MAV_TYPE_ONBOARD_CONTROLLER
    assert (beat.get_srcSystem(), beat.get_srcComponent()) == (42, 196)
    loop.run(1.5)
    assert loop.session.connected
    assert loop.sim.vehicles[0].endpoint.links[OFFBOARD_LINK].seen_senders == {(42, 196)}


def test_garbage_and_other_systems_are_counted_not_raised() -> None:
    session = MavlinkSession(1, 0.0)
    session.receive_datagram(b"\xfd\x09\x00garbage", 0.0)
    other = MavlinkSession(1, 0.0, own_sysid=7, own_compid=1)
    other.handle_timer(0.0)
    for data in other.datagrams_to_send():
        session.receive_datagram(data, 0.0)
    assert session.counters["bad_datagrams"] == 1
    assert session.counters["other_systems"] == 2  # the stranger's heartbeat and TIMESYNC request
    assert session.next_event() is None


def test_a_frame_with_a_bad_crc_from_the_vehicle_is_counted_not_taken() -> None:
    session = MavlinkSession(1, 0.0)
    vehicle = MavlinkSession(200, 0.0, own_sysid=1, own_compid=1)
    vehicle.handle_timer(0.0)
    frame = vehicle.datagrams_to_send()[0]  # its heartbeat
    assert not session.receive_datagram(frame[:-1] + bytes([frame[-1] ^ 0xFF]), 0.0)
    assert session.counters["bad_frames"] == 1 and session.last_heard_s == -float("inf")


def test_a_boot_clock_that_goes_back_reports_a_restart_once() -> None:
    session = MavlinkSession(1, 0.0)
    codec = mav.MAVLink(None, srcSystem=1, srcComponent=1)

    def attitude(boot_ms: int) -> bytes:
        return bytes(codec.attitude_quaternion_encode(boot_ms, 1, 0, 0, 0, 0, 0, 0, [0.0] * 4).pack(codec))

    for boot_ms in (40_000, 40_100, 39_900, 40_200):  # a reordered frame is no restart
        session.receive_datagram(attitude(boot_ms), 0.0)
    assert session.next_event() is None
    session.receive_datagram(attitude(300), 1.0)
    session.receive_datagram(attitude(400), 1.1)
    assert session.next_event() == VehicleRestarted(40_200, 300) and session.next_event() is None
    assert session.counters["vehicle_restarts"] == 1


def test_the_autopilots_hover_thrust_is_read_only_while_its_attitude_setpoint_is_fresh() -> None:
    """ATTITUDE_TARGET is stamped with its attitude setpoint's time (PX4): a fresh one gives the
    thrust a take-over engages from; a stale one (rate OFFBOARD), a zero thrust (none since boot)
    or a non-finite one gives none, and its old stamp is no restart."""
    session = MavlinkSession(1, 0.0)
    codec = mav.MAVLink(None, srcSystem=1, srcComponent=1)

    def send(message: object, now: float) -> None:
        session.receive_datagram(bytes(message.pack(codec)), now)  # type: ignore[attr-defined]

    def clock(boot_ms: int) -> object:
        return codec.attitude_quaternion_encode(boot_ms, 1, 0, 0, 0, 0, 0, 0, [0.0] * 4)

    def target(stamp_ms: int, thrust: float) -> object:
        return codec.attitude_target_encode(stamp_ms, 0, [1.0, 0, 0, 0], 0, 0, 0, thrust)

    assert session.hover_thrust_norm() is None
    send(clock(50_000), 0.0)
    send(target(49_900, 0.42), 0.0)
    assert session.hover_thrust_norm() == pytest.approx(0.42)
    send(clock(50_800), 0.8)
    assert session.hover_thrust_norm() == pytest.approx(0.42)  # 0.9 s old: two periods of its 2 Hz stream
    send(clock(51_000), 1.0)
    assert session.hover_thrust_norm() is None  # 1.1 s old: the autopilot no longer flies it
    send(target(1_000, 0.5), 1.0)  # a stamp 50 s back: no restart
    assert session.next_event() is None and session.counters["vehicle_restarts"] == 0
    send(target(51_000, 0.0), 1.0)
    send(target(51_000, math.nan), 1.0)
    assert session.counters["attitude_targets_without_thrust"] == 2
    assert session.hover_thrust_norm() is None


def test_a_signed_session_flies_a_signed_vehicle() -> None:
    key = bytes(range(32))
    clock = 60_000_000_000
    spec = VehicleSpec("vehicle1", preset("iris"), np.zeros(3), 1, 14580, GATEWAY_ADDR)
    loop = Loop()
    loop.sim = Simulation([spec], SimSettings(signing_key=key), 0.0, signing_clock_10us=lambda: clock)
    loop.session = MavlinkSession(1, 0.0, signing_key=key, wall_clock_10us=lambda: clock + 1)
    loop.run(1.2)
    loop.thrust = 0.3
    loop.run(0.5)
    loop.session.request_mode(*OFFBOARD, loop.t)
    loop.run(1.2)
    assert ModeConfirmed(*OFFBOARD) in loop.events
    counters = loop.sim.vehicles[0].endpoint.counters
    assert not [k for k in counters if k.startswith("signing_rejected")], counters
    assert not [k for k in loop.session.counters if k.startswith("signing_rejected")], loop.session.counters


def test_pacing_to_a_16_hz_radio_loses_no_frame_to_the_rate_limit_and_commands_go_first() -> None:
    radio = SimSettings(uplink=LinkProfile(rate_limit_hz=16.0))
    for paced in (False, True):
        loop = Loop(radio, uplink_rate_hz=16.0 if paced else 0.0)
        loop.thrust = 0.0
        loop.run(1.0)  # 20 Hz setpoints into a 16 Hz radio: the radio drops some either way
        loop.session.request_mode(*OFFBOARD, loop.t)
        loop.run(1.5)
        loop.session.arm(loop.t)
        loop.run(1.5)
        counters = loop.sim.vehicles[0].uplink.counters
        if paced:
            assert loop.session.counters["setpoints_displaced"] > 0  # 20 Hz leaves no slot free: commands take one
            c = loop.session.counters
            intervals = c["streams_trimmed"] + c["stream_trim_refused"] + c["streams_requested"]
            assert loop.session.armed and c["commands_sent"] == 2 + intervals  # no retry needed
        else:
            assert counters["dropped_rate"] > 10


KEY = bytes(range(32))
WALL_10US = 60_000_000_000  # any wall clock, in 10 us units since 2015


class SignedLoop(Loop):
    """Loop with signing on both ends; each end has its own virtual wall clock."""

    def __init__(self) -> None:
        super().__init__()
        self.gateway_wall = WALL_10US
        self.vehicle_wall = WALL_10US
        self.restart_vehicle()
        self.session = MavlinkSession(1, 0.0, signing_key=KEY, wall_clock_10us=lambda: self.gateway_wall)

    def restart_vehicle(self) -> None:
        spec = VehicleSpec("vehicle1", preset("iris"), np.zeros(3), 1, 14580, GATEWAY_ADDR)
        self.sim = Simulation(
            [spec], SimSettings(signing_key=KEY), self.t, signing_clock_10us=lambda: self.vehicle_wall
        )

    def run(self, seconds: float) -> None:
        steps = round(seconds / 0.005)
        for _ in range(steps):
            self.gateway_wall += 500
            self.vehicle_wall += 500
            super().run(0.005)


def _vehicle_frame(message: object, key: bytes, stamp_10us: int) -> bytes:
    """A frame from sysid 1 / compid 1 (the vehicle's identity), signed with ``key`` at ``stamp_10us``."""
    codec = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    codec.signing.secret_key, codec.signing.sign_outgoing, codec.signing.timestamp = key, True, stamp_10us
    return bytes(message.pack(codec))  # type: ignore[attr-defined]


def _heartbeat(custom_main: int, armed: bool) -> object:
    base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return mav.MAVLink_heartbeat_message(
        mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, base, custom_main << 16, mav.MAV_STATE_ACTIVE, 3
    )


def test_a_forged_far_future_frame_changes_nothing_in_the_gateway() -> None:
    loop = SignedLoop()
    loop.run(1.2)
    assert loop.session.connected
    year = 3_153_600_000_000
    forged = _vehicle_frame(_heartbeat(6, True), bytes(32 * [9]), loop.gateway_wall + year)
    assert loop.session.receive_datagram(forged, loop.t) is False
    assert loop.session.counters["signing_rejected:bad_signature"] == 1
    assert not loop.session.armed and loop.session.mode != OFFBOARD
    heard = loop.session.last_heartbeat_s
    loop.run(1.1)
    assert loop.session.last_heartbeat_s > heard  # the vehicle's next signed heartbeat is taken
    assert not [k for k in loop.session.counters if k in ("signing_rejected:replayed", "signing_rejected:stale_stream")]


def test_with_signing_an_unsigned_heartbeat_changes_neither_mode_nor_armed() -> None:
    loop = SignedLoop()
    loop.run(1.2)
    mode = loop.session.mode
    codec = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    spoof = bytes(_heartbeat(4, True).pack(codec))  # type: ignore[attr-defined]
    assert loop.session.receive_datagram(spoof, loop.t) is False
    assert loop.session.mode == mode and not loop.session.armed
    assert loop.session.counters["signing_rejected:unsigned"] == 1


def test_with_signing_an_undecoded_frame_proves_liveness_only_when_signed() -> None:
    """Frames the session never decodes (ATTITUDE here) still pass the signature check first."""
    loop = SignedLoop()
    loop.run(1.2)
    assert loop.session.counters["not_decoded"] > 0  # the vehicle's signed streams before the trim
    assert not [k for k in loop.session.counters if k.startswith("signing_rejected")]
    heard = loop.session.last_heard_s
    attitude = mav.MAVLink_attitude_message(1000, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    forged = _vehicle_frame(attitude, bytes(32 * [9]), loop.gateway_wall + 100)
    unsigned = bytes(attitude.pack(mav.MAVLink(None, srcSystem=1, srcComponent=1)))
    later = loop.t + 0.5
    assert loop.session.receive_datagram(forged, later) is False
    assert loop.session.receive_datagram(unsigned, later) is False
    assert loop.session.last_heard_s == heard
    assert loop.session.counters["signing_rejected:bad_signature"] == 1
    assert loop.session.counters["signing_rejected:unsigned"] == 1


def test_with_signing_an_unsigned_radio_status_is_still_taken() -> None:
    loop = SignedLoop()
    codec = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    radio = bytes(codec.radio_status_encode(200, 190, 0, 0, 0, 0, 0).pack(codec))
    assert loop.session.receive_datagram(radio, 0.0) is True


def test_a_vehicle_restarted_after_ten_minutes_of_gateway_uptime_accepts_the_gateway() -> None:
    loop = SignedLoop()
    loop.run(1.2)
    loop.thrust = 0.0
    loop.gateway_wall += 600 * 100_000  # ten minutes of uptime on the wall clock
    loop.vehicle_wall += 600 * 100_000
    loop.run(0.5)
    loop.restart_vehicle()  # a new process: no streams, its local stamp is its wall clock
    loop.run(1.2)
    loop.session.request_mode(*OFFBOARD, loop.t)
    loop.run(1.2)
    counters = loop.sim.vehicles[0].endpoint.counters
    assert not [k for k in counters if k.startswith("signing_rejected")], counters
    assert loop.session.mode == OFFBOARD


def test_only_frames_taken_from_the_vehicle_may_teach_its_address() -> None:
    session = MavlinkSession(1, 0.0)
    assert session.receive_datagram(b"\x00stray datagram\x00", 0.0) is False
    other = MavlinkSession(1, 0.0, own_sysid=7, own_compid=1)
    other.handle_timer(0.0)
    assert [session.receive_datagram(d, 0.0) for d in other.datagrams_to_send()] == [False, False]
    codec = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    assert session.receive_datagram(bytes(_heartbeat(4, False).pack(codec)), 0.0) is True  # type: ignore[attr-defined]


def test_timesync_round_trips_give_the_one_way_latency() -> None:
    session = MavlinkSession(1, 0.0)
    codec = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    assert session.one_way_latency_s is None
    for k in range(3):
        now = 2.0 * k
        session.handle_timer(now)
        sent = [mav.MAVLink(None).parse_buffer(d) for d in session.datagrams_to_send(now)]
        (request,) = [m for batch in sent for m in batch or [] if m.get_type() == "TIMESYNC"]
        assert request.tc1 == 0
        reply = codec.timesync_encode(123, request.ts1)
        session.receive_datagram(bytes(reply.pack(codec)), now + 0.08)
    stray = codec.timesync_encode(5, 999)  # answers no request of ours
    session.receive_datagram(bytes(stray.pack(codec)), 7.0)
    assert session.one_way_latency_s == pytest.approx(0.04)
    assert session.counters["timesync_round_trips"] == 3


def _frames_per_s(loop: Loop, seconds: float) -> float:
    before = sum(loop.received.values())
    loop.run(seconds)
    return (sum(loop.received.values()) - before) / seconds


def test_the_vehicle_streams_only_what_the_session_reads_once_trimmed() -> None:
    untrimmed = Loop(trim_telemetry=False)
    untrimmed.run(1.5)
    full = _frames_per_s(untrimmed, 2.0)
    loop = Loop()
    loop.run(1.5)  # connect, then one SET_MESSAGE_INTERVAL per unused stream, each ACKed
    trimmed = _frames_per_s(loop, 2.0)
    assert full > 300 and trimmed < 70, (
        full,
        trimmed,
    )  # PX4's onboard rates vs HEARTBEAT, ATTITUDE_QUATERNION, EXTENDED_SYS_STATE
    loop.received.clear()
    loop.run(2.0)
    assert set(loop.received) <= HANDLED_MESSAGES, sorted(set(loop.received) - HANDLED_MESSAGES)  # the rest is off
    counters = loop.session.counters
    assert counters["streams_trimmed"] >= 8 and counters["stream_trim_refused"] == 0
    assert not untrimmed.session.counters["streams_trimmed"] and untrimmed.session.counters["not_decoded"] > 500
    assert loop.session.connected and loop.session.q_wxyz is not None  # what it reads still arrives


def test_px4s_50_hz_attitude_is_asked_down_to_what_the_gateway_needs_once_per_boot() -> None:
    loop = Loop()
    loop.run(3.0)  # the trims, then the attitude stream's first second judged
    assert loop.session.counters["stream_caps_asked"] == 1 and loop.session.counters["streams_requested"] >= 1
    loop.received.clear()
    loop.run(2.0)
    attitude_hz = loop.received[mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION] / 2.0
    assert attitude_hz == pytest.approx(ATTITUDE_STREAM_HZ, rel=0.1)
    loop.run(3.0)
    assert loop.session.counters["stream_caps_asked"] == 1  # decided for this boot
    loop.sim = Simulation(list(s.spec for s in loop.sim.vehicles), SimSettings(), loop.t)  # rebooted: 50 Hz again
    loop.run(3.0)
    assert loop.session.counters["stream_caps_asked"] == 2


def test_an_attitude_stream_at_the_rate_already_is_left_alone() -> None:
    """ArduPilot is asked for 25 Hz on connect: measured at that, it is not asked again."""
    loop = Loop(SimSettings(autopilot="ardupilot", params={"GUID_OPTIONS": 1.0}), autopilot=ARDUPILOT)
    loop.run(4.0)
    assert loop.session.counters["stream_caps_asked"] == 0
    loop.received.clear()
    loop.run(2.0)
    assert loop.received[mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION] / 2.0 == pytest.approx(ATTITUDE_STREAM_HZ, rel=0.1)


def test_trims_wait_while_armed_on_a_paced_uplink() -> None:
    loop = Loop(uplink_rate_hz=16.0)
    loop.sim.vehicles[0].endpoint.armed = True  # a vehicle already flying when the gateway joins
    loop.run(1.5)
    assert loop.session.connected and loop.session.armed
    assert loop.session.counters["streams_trimmed"] == 0  # no command took a setpoint's slot
    loop.sim.vehicles[0].endpoint.armed = False
    loop.run(3.0)
    assert loop.session.counters["streams_trimmed"] >= 8


def test_a_restarted_vehicle_is_trimmed_again() -> None:
    loop = Loop()
    loop.run(1.5)
    first = loop.session.counters["streams_trimmed"]
    loop.sim = Simulation(list(s.spec for s in loop.sim.vehicles), SimSettings(), loop.t)  # rebooted: PX4's defaults
    loop.run(2.0)
    assert loop.of(VehicleRestarted) and loop.session.counters["streams_trimmed"] >= 2 * first


def test_only_handled_messages_are_decoded() -> None:
    handlers = {
        getattr(mav, f"MAVLINK_MSG_ID_{name[len('_on_') :].upper()}")
        for name, _ in inspect.getmembers(MavlinkSession, inspect.isfunction)
        if name.startswith("_on_")
    }
    assert handlers == HANDLED_MESSAGES


def test_an_arducopter_is_prepared_once_then_ready_and_again_after_it_reboots() -> None:
    loop = Loop(SimSettings(autopilot="ardupilot", params={"GUID_OPTIONS": 1.0}), autopilot=ARDUPILOT)
    loop.run(1.5)
    assert loop.of(VehicleReady) == [VehicleReady("ardupilot")] and loop.session.prepared
    assert loop.sim.vehicles[0].endpoint.params["GUID_OPTIONS"] == 9.0  # bit 3 added, bit 0 kept
    assert loop.session.counters["streams_requested"] == 2
    assert loop.received[mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION] > 0  # asked for: ArduCopter streams nothing unasked
    loop.run(2.0)
    assert loop.session.counters["param_set:GUID_OPTIONS"] == 1  # once: confirmed, nothing more is sent
