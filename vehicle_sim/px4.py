"""A PX4-like MAVLink endpoint and commander for one simulated vehicle: sans-IO.

Feed ``receive_datagram(link, data, addr, now)`` and ``update_vehicle(view)``, call
``handle_timer(now)`` when ``get_timer()`` says, send what ``datagrams_to_send()`` returns, and
fly what ``demand()`` says. It follows px4-conformance.md (section 10 is the checklist).

Theory of operation.
  * Links: each has a local port, a default remote, and a partner fixed by the first datagram
    that arrives (PX4's rule); replies go to the partner, or to the default remote before one is
    known. Each has a stream table (PX4's onboard or normal-mode rates), changed by
    SET_MESSAGE_INTERVAL. MAVLink 2 throughout; with a signing key every outgoing frame is
    signed and only signed frames are accepted, except PX4's unsigned exceptions.
  * Commander: the user's intended mode, the effective mode (the intended one, or a failsafe
    fallback), armed state and its rules (checks that the force value never bypasses, no normal
    disarm in the air, kill, auto-disarm), the offboard signal (SET_ATTITUDE_TARGET with attitude
    or roll and pitch rates, SET_POSITION_TARGET_* with a position, velocity or acceleration;
    tracked in every mode, lost after COM_OF_LOSS_T) and the loss failsafe with PX4's defaults.
  * What it never does: ACK a command not addressed to it, act on a sender using its own
    sysid/compid, apply setpoints outside OFFBOARD, raise on any input (bad bytes are counted).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mav

from mhg_common.mavlink_frames import split_frames
from mhg_common.mavlink_signing import Rejection, SigningState
from mhg_geometry.rotations import euler_from_quaternion, rotation_from_unit_quaternion, yaw_from_quaternion
from vehicle_sim.model import GRAVITY_M_S2, FloatArray
from vehicle_sim.modes import FALLBACK_CHAIN, Mode, mode_from_numbers

Address = tuple[str, int]
FORCE_MAGIC = 21196
MASK_ROLL_RATE_IGNORE, MASK_PITCH_RATE_IGNORE, MASK_YAW_RATE_IGNORE = 1, 2, 4
MASK_THRUST_BODY_SET, MASK_THROTTLE_IGNORE, MASK_ATTITUDE_IGNORE = 32, 64, 128
UNSIGNED_ALLOWED = frozenset(
    (
        mav.MAVLINK_MSG_ID_HEARTBEAT,
        mav.MAVLINK_MSG_ID_RADIO_STATUS,
        mav.MAVLINK_MSG_ID_ADSB_VEHICLE,
        mav.MAVLINK_MSG_ID_COLLISION,
    )
)
HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M = 47.397742, 8.545594, 488.0
EARTH_RADIUS_M = 6_378_137.0

DEFAULT_PARAMS: dict[str, float] = {
    "COM_OF_LOSS_T": 1.0,
    "COM_OBL_RC_ACT": 0.0,
    "NAV_RCL_ACT": 2.0,
    "COM_FAIL_ACT_T": 5.0,
    "NAV_DLL_ACT": 0.0,
    "COM_DL_LOSS_T": 10.0,
    "COM_DISARM_PRFLT": 10.0,
    "COM_DISARM_LAND": 2.0,
    "MPC_LAND_SPEED": 0.7,
    "MIS_TAKEOFF_ALT": 2.5,
    "RTL_RETURN_ALT": 60.0,
    "MPC_THR_HOVER": 0.5,
    "THR_MDL_FAC": 0.0,
    "MAV_SYS_ID": 1.0,
    "MAV_TYPE": 2.0,
    "MAV_FWDEXTSP": 1.0,
    "EKF2_EV_CTRL": 0.0,
}
INT_PARAMS = frozenset(
    ("COM_OBL_RC_ACT", "NAV_RCL_ACT", "NAV_DLL_ACT", "MAV_SYS_ID", "MAV_TYPE", "MAV_FWDEXTSP", "EKF2_EV_CTRL")
)
EV_ESTIMATOR_TYPES = frozenset((0, 1, 2, 3))  # UNKNOWN, NAIVE, VISION, VIO: EKF2 fuses these; MOCAP (6) it does not
EV_POSE_FRAMES = frozenset((1, 4, 20, 21))  # LOCAL_NED, LOCAL_ENU, LOCAL_FRD, LOCAL_FLU
EV_TIMEOUT_S = 0.5

ONBOARD_STREAMS_HZ: dict[int, float] = {
    mav.MAVLINK_MSG_ID_ATTITUDE: 100.0,
    mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    mav.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
    mav.MAVLINK_MSG_ID_HIGHRES_IMU: 50.0,
    mav.MAVLINK_MSG_ID_ODOMETRY: 30.0,
    mav.MAVLINK_MSG_ID_TIMESYNC: 10.0,
    mav.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
    mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    mav.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    mav.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
}
NORMAL_STREAMS_HZ: dict[int, float] = {
    mav.MAVLINK_MSG_ID_ATTITUDE: 15.0,
    mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    mav.MAVLINK_MSG_ID_ATTITUDE_TARGET: 2.0,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1.0,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    mav.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    mav.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    mav.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
}


@dataclass(frozen=True, slots=True, eq=False)
class VehicleView:
    """What the autopilot's estimator knows (the simulator passes the truth)."""

    position_ned_m: FloatArray
    velocity_ned_m_s: FloatArray
    q_wxyz: FloatArray
    rates_frd_rad_s: FloatArray
    accel_frd_m_s2: FloatArray
    landed: bool


class DemandKind(StrEnum):
    """What sort of thing the onboard controllers must fly."""

    OFF = "off"
    """Motors stopped."""
    RATES = "rates"
    """Body rates + normalised thrust, from setpoint number ``setpoint_seq``."""
    ATTITUDE = "attitude"
    """q + thrust + yaw rate."""
    POSITION = "position"
    """Hold target_ned_m at yaw_rad."""
    DESCEND = "descend"
    """Level, down at descent_m_s, holding target_ned_m's x-y unless it is None."""


@dataclass(frozen=True, slots=True, eq=False)
class Demand:
    """What the onboard controllers must fly now (see DemandKind for what each field means)."""

    kind: DemandKind
    rates_frd_rad_s: FloatArray = field(default_factory=lambda: np.zeros(3))
    thrust_norm: float = 0.0
    q_wxyz: FloatArray = field(default_factory=lambda: np.array([1.0, 0, 0, 0]))
    target_ned_m: FloatArray | None = None
    yaw_rad: float = 0.0
    descent_m_s: float = 0.0
    setpoint_seq: int = 0


_OFF = Demand(DemandKind.OFF)
"""Motors stopped (one shared instance: a demand is never changed)."""


@dataclass(slots=True)
class Link:
    """One MAVLink link of the vehicle (offboard API or GCS)."""

    name: str
    onboard: bool
    default_remote: Address
    codec: mav.MAVLink
    decoder: mav.MAVLink
    partner: Address | None = None
    intervals_s: dict[int, float] = field(default_factory=dict)
    next_due_s: dict[int, float] = field(default_factory=dict)
    seen_senders: set[tuple[int, int]] = field(default_factory=set)


class _Sink:
    """pymavlink wants a file to write to; this one collects nothing (we pack explicitly)."""

    def write(self, data: bytes) -> None:
        del data


@dataclass(slots=True)
class _Outgoing:
    link: int
    data: bytes
    address: Address


class Px4Endpoint:
    """One vehicle's PX4 personality (see the module docstring)."""

    def __init__(
        self,
        sysid: int,
        links: list[tuple[str, bool, Address]],
        now: float,
        position_estimate: bool = True,
        signing_key: bytes | None = None,
        params: dict[str, float] | None = None,
        wall_clock_10us: Callable[[], int] | None = None,
        on_output: Callable[[], None] | None = None,
    ) -> None:
        """``on_output`` is called whenever a frame is queued for ``datagrams_to_send``, so the
        caller can schedule the send without polling every endpoint."""
        if not 1 <= sysid <= 254:
            raise ValueError(f"sysid must be 1..254, got {sysid}")
        self.sysid = sysid
        self.boot_s = now
        self.params = dict(DEFAULT_PARAMS)
        self.params["MAV_SYS_ID"] = float(sysid)
        self.params.update(params or {})
        self.has_own_position = position_estimate
        self.external_vision_s = -math.inf
        self.links = [self._make_link(name, onboard, remote, i) for i, (name, onboard, remote) in enumerate(links)]
        self.counters: Counter[str] = Counter()
        self._out: list[_Outgoing] = []
        self._on_output = on_output
        self._signing: SigningState | None = None
        self._wall_clock_10us = wall_clock_10us
        if signing_key is not None:
            self.set_signing_key(signing_key)
        self.armed = False
        self.armed_s = 0.0
        self.took_off = False
        self.landed_since_s: float | None = now
        self.killed = False
        self.intended = Mode.POSCTL
        self.effective = Mode.POSCTL
        self.failsafe_since_s: float | None = None
        self.offboard_signal_s = -math.inf
        self.last_setpoint: Demand | None = None
        self._setpoint_seq = 0
        self.mode_entered_s = now
        self.mode_anchor: FloatArray | None = None
        self.view = VehicleView(
            np.zeros(3), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3), np.array([0, 0, -GRAVITY_M_S2]), True
        )
        self.home_ned_m = np.zeros(3)
        self.last_gcs_heartbeat_s = -math.inf
        self._last_now = now
        self._next_heartbeat_s = now
        self._rtl_phase = "climb"

    # -- links and codec ------------------------------------------------------------------------

    def _make_link(self, name: str, onboard: bool, remote: Address, index: int) -> Link:
        codec = mav.MAVLink(_Sink(), srcSystem=self.sysid, srcComponent=1)
        codec.robust_parsing = True
        codec.signing.link_id = index
        # The decoder never holds the key: pymavlink would store a stream's timestamp before
        # verifying the signature; mhg_common.mavlink_signing checks every frame instead.
        decoder = mav.MAVLink(_Sink(), srcSystem=self.sysid, srcComponent=1)
        decoder.robust_parsing = True
        link = Link(name, onboard, remote, codec, decoder)
        rates = ONBOARD_STREAMS_HZ if onboard else NORMAL_STREAMS_HZ
        link.intervals_s = {msg_id: 1.0 / hz for msg_id, hz in rates.items()}
        return link

    def set_signing_key(self, key: bytes | None, timestamp_10us: int = 0) -> None:
        """Provision (32-byte key) or clear (None) MAVLink 2 signing on every link."""
        if key is not None and len(key) != 32:
            raise ValueError(f"a signing key is 32 bytes, got {len(key)}")
        now_10us = self._wall_clock_10us() if self._wall_clock_10us else 0
        previous = self._signing
        # PX4: max(requested, the current stamp if the key is the same, the wall clock).
        same = previous is not None and previous.key == key
        stamp = max(timestamp_10us, now_10us, previous.timestamp_10us if same and previous else 0)
        self._signing = SigningState(key, stamp) if key is not None else None
        for link in self.links:
            link.codec.signing.secret_key = key
            link.codec.signing.sign_outgoing = key is not None

    def _send(self, link_index: int, message: Any) -> None:
        link = self.links[link_index]
        if self._signing is not None:
            wall = self._wall_clock_10us() if self._wall_clock_10us else 0
            link.codec.signing.timestamp = self._signing.next_outgoing(wall)
        data = bytes(message.pack(link.codec))
        link.codec.seq = (link.codec.seq + 1) % 256
        self._out.append(_Outgoing(link_index, data, link.partner or link.default_remote))
        if self._on_output is not None:
            self._on_output()

    def _broadcast(self, message_factory: Callable[[mav.MAVLink], Any]) -> None:
        for i, link in enumerate(self.links):
            self._send(i, message_factory(link.codec))

    def datagrams_to_send(self) -> list[tuple[int, bytes, Address]]:
        """(link index, bytes, destination) to transmit, oldest first."""
        out = [(o.link, o.data, o.address) for o in self._out]
        self._out.clear()
        return out

    # -- input ----------------------------------------------------------------------------------

    def receive_datagram(self, link_index: int, data: bytes, addr: Address, now: float) -> None:
        """Parse one UDP datagram from ``addr`` on a link; anything malformed is counted and dropped.
        A datagram that is not whole MAVLink frames (mhg_common.mavlink_frames) is refused before
        the robust parser scans it byte by byte, and cannot become the link's partner."""
        link = self.links[link_index]
        if split_frames(data) is None:
            self.counters["bad_datagrams"] += 1
            return
        if link.partner is None:
            link.partner = addr
            self.counters["partner_set"] += 1
        self.counters["datagrams_in"] += 1
        try:
            messages = link.decoder.parse_buffer(data) or []
        except mav.MAVError as err:  # pymavlink raises this for frames it cannot take even when robust
            self.counters["bad_frames"] += 1
            self.counters[f"bad_frames:{type(err).__name__}"] += 1
            return
        for message in messages:
            if message.get_type() == "BAD_DATA":
                self.counters["bad_frames"] += 1
                continue
            if self._signing is not None:
                rejection = self._signing.check(bytes(message.get_msgbuf()))
                if rejection is not None and not (
                    rejection is Rejection.UNSIGNED and message.get_msgId() in UNSIGNED_ALLOWED
                ):
                    self.counters[f"signing_rejected:{rejection.value}"] += 1
                    continue
            self._dispatch(link_index, message, now)

    def _dispatch(self, link_index: int, message: Any, now: float) -> None:
        src = (message.get_srcSystem(), message.get_srcComponent())
        if src == (self.sysid, 1):
            self.counters["dropped_own_id"] += 1
            return
        link = self.links[link_index]
        link.seen_senders.add(src)
        self.counters["messages_in"] += 1
        kind = message.get_type()
        handler = getattr(self, f"_on_{kind.lower()}", None)
        if handler is None:
            self.counters[f"ignored:{kind}"] += 1
            return
        handler(link_index, message, now)
        self._forward(link_index, message)

    def _forward(self, link_index: int, message: Any) -> None:
        """PX4's -f: relay other systems' messages to the other links."""
        if message.get_srcSystem() == self.sysid or message.get_type() == "SETUP_SIGNING":
            return
        raw = bytes(message.get_msgbuf())
        for i, link in enumerate(self.links):
            if i != link_index and link.partner is not None:
                self._out.append(_Outgoing(i, raw, link.partner))

    def _addressed_to_me(self, target_system: int, target_component: int, any_component: bool = False) -> bool:
        return target_system in (0, self.sysid) and (any_component or target_component in (0, 1))

    # -- message handlers -----------------------------------------------------------------------

    def _on_heartbeat(self, link_index: int, message: Any, now: float) -> None:
        if message.type == mav.MAV_TYPE_GCS:
            self.last_gcs_heartbeat_s = now

    def _on_command_long(self, link_index: int, message: Any, now: float) -> None:
        any_component = message.command in (
            mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
            mav.MAV_CMD_REQUEST_PROTOCOL_VERSION,
        )
        if not self._addressed_to_me(message.target_system, message.target_component, any_component):
            self.counters["commands_not_for_us"] += 1
            return
        params = [
            message.param1,
            message.param2,
            message.param3,
            message.param4,
            message.param5,
            message.param6,
            message.param7,
        ]
        if abs(params[4] - 2**31) < 2 and abs(params[5] - 2**31) < 2:
            self._ack(link_index, message, mav.MAV_RESULT_DENIED)
            return
        self._command(link_index, message, message.command, params, now)

    def _on_command_int(self, link_index: int, message: Any, now: float) -> None:
        if not self._addressed_to_me(message.target_system, message.target_component):
            self.counters["commands_not_for_us"] += 1
            return
        if message.frame != mav.MAV_FRAME_GLOBAL_INT:
            self._ack(link_index, message, 9)  # MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME
            return
        params = [
            message.param1,
            message.param2,
            message.param3,
            message.param4,
            float(message.x),
            float(message.y),
            message.z,
        ]
        self._command(link_index, message, message.command, params, now)

    def _ack(self, link_index: int, message: Any, result: int, command: int | None = None) -> None:
        self._send(
            link_index,
            self.links[link_index].codec.command_ack_encode(
                message.command if command is None else command,
                result,
                0,
                0,
                message.get_srcSystem(),
                message.get_srcComponent(),
            ),
        )
        self.counters[f"ack:{result}"] += 1

    def _statustext(self, text: str, severity: int = mav.MAV_SEVERITY_CRITICAL) -> None:
        self._broadcast(lambda codec: codec.statustext_encode(severity, text.encode()[:50]))

    def _command(self, link_index: int, message: Any, command: int, p: list[float], now: float) -> None:
        if command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            result = self._arm_disarm(p[0], p[1], now)
            if result is not None:
                self._ack(link_index, message, result)
        elif command == mav.MAV_CMD_DO_SET_MODE:
            self._ack(link_index, message, self._set_mode(p[0], p[1], p[2], now))
        elif command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._ack(link_index, message, self._set_interval(link_index, p[0], p[1], now))
        elif command == mav.MAV_CMD_REQUEST_MESSAGE:
            sent = self._send_message(link_index, int(p[0]), now, requested=True)
            self._ack(link_index, message, mav.MAV_RESULT_ACCEPTED if sent else mav.MAV_RESULT_DENIED)
        elif command == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(link_index, message, mav.MAV_RESULT_ACCEPTED)
            self._send_message(link_index, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION, now, requested=True)
        elif command == mav.MAV_CMD_GET_HOME_POSITION:
            self._ack(link_index, message, mav.MAV_RESULT_ACCEPTED)
            self._send_message(link_index, mav.MAVLINK_MSG_ID_HOME_POSITION, now, requested=True)
        elif command == mav.MAV_CMD_NAV_TAKEOFF:
            ok = self.armed and self._can_run(Mode.TAKEOFF, now)
            if ok:
                self._enter(Mode.TAKEOFF, now)
            self._ack(link_index, message, mav.MAV_RESULT_ACCEPTED if ok else mav.MAV_RESULT_TEMPORARILY_REJECTED)
        elif command == mav.MAV_CMD_NAV_LAND:
            self._enter(Mode.LAND, now)
            self._ack(link_index, message, mav.MAV_RESULT_ACCEPTED)
        else:
            self._ack(link_index, message, mav.MAV_RESULT_UNSUPPORTED)

    def _on_set_mode(self, link_index: int, message: Any, now: float) -> None:
        if message.target_system not in (0, self.sysid):
            return
        main, sub = (message.custom_mode >> 16) & 0xFF, (message.custom_mode >> 24) & 0xFF
        result = self._set_mode(float(message.base_mode), float(main), float(sub), now)
        self._ack(link_index, message, result, command=mav.MAV_CMD_DO_SET_MODE)

    def _on_set_attitude_target(self, link_index: int, message: Any, now: float) -> None:
        if (
            not self._addressed_to_me(message.target_system, message.target_component)
            or self.params["MAV_FWDEXTSP"] != 1
        ):
            self.counters["setpoints_not_for_us"] += 1
            return
        values = [*message.q, message.body_roll_rate, message.body_pitch_rate, message.body_yaw_rate, message.thrust]
        if not all(math.isfinite(v) for v in values):
            self.counters["setpoints_non_finite"] += 1
            return
        mask = message.type_mask
        attitude = not mask & MASK_ATTITUDE_IGNORE
        rates = not mask & MASK_ROLL_RATE_IGNORE and not mask & MASK_PITCH_RATE_IGNORE
        if not (attitude or rates):
            self.counters["setpoints_without_control"] += 1
            return
        self.offboard_signal_s = now
        self.counters["setpoints_in"] += 1
        thrust = (
            self.last_setpoint.thrust_norm
            if self.last_setpoint is not None and mask & MASK_THROTTLE_IGNORE
            else message.thrust
        )
        thrust = min(1.0, max(0.0, float(thrust)))
        self._setpoint_seq += 1
        if attitude:
            q = np.array(message.q, dtype=float)
            norm = float(np.linalg.norm(q))
            if norm < 1e-6:
                self.counters["setpoints_bad_quaternion"] += 1
                return
            yaw_rate = 0.0 if mask & MASK_YAW_RATE_IGNORE else float(message.body_yaw_rate)
            self.last_setpoint = Demand(
                DemandKind.ATTITUDE, np.array([0.0, 0.0, yaw_rate]), thrust, q / norm, setpoint_seq=self._setpoint_seq
            )
        else:
            yaw = 0.0 if mask & MASK_YAW_RATE_IGNORE else float(message.body_yaw_rate)
            rate_vector = np.array([message.body_roll_rate, message.body_pitch_rate, yaw], dtype=float)
            self.last_setpoint = Demand(DemandKind.RATES, rate_vector, thrust, setpoint_seq=self._setpoint_seq)

    def _on_set_position_target_local_ned(self, link_index: int, message: Any, now: float) -> None:
        if not self._addressed_to_me(message.target_system, message.target_component):
            return
        ignore_position, ignore_velocity, ignore_accel = 0b111, 0b111000, 0b111000000
        mask = message.type_mask
        if (
            (mask & ignore_position) != ignore_position
            or (mask & ignore_velocity) != ignore_velocity
            or (mask & ignore_accel) != ignore_accel
        ):
            self.offboard_signal_s = now  # counts as the offboard signal; position setpoints are not flown here
            self.counters["position_setpoints_in"] += 1

    def _on_set_position_target_global_int(self, link_index: int, message: Any, now: float) -> None:
        self._on_set_position_target_local_ned(link_index, message, now)

    def _on_param_request_list(self, link_index: int, message: Any, now: float) -> None:
        if message.target_system in (0, self.sysid):
            for index, name in enumerate(sorted(self.params)):
                self._param_value(link_index, name, index)

    def _on_param_request_read(self, link_index: int, message: Any, now: float) -> None:
        if message.target_system not in (0, self.sysid):
            return
        names = sorted(self.params)
        name = (
            message.param_id
            if message.param_index < 0
            else (names[message.param_index] if message.param_index < len(names) else "")
        )
        if name in self.params:
            self._param_value(link_index, name, names.index(name))

    def _on_param_set(self, link_index: int, message: Any, now: float) -> None:
        if message.target_system not in (0, self.sysid) or message.param_id not in self.params:
            self.counters["param_set_refused"] += 1
            return
        if not math.isfinite(message.param_value):
            self.counters["param_set_refused"] += 1
            return
        self.params[message.param_id] = float(
            round(message.param_value) if message.param_id in INT_PARAMS else message.param_value
        )
        self._param_value(link_index, message.param_id, sorted(self.params).index(message.param_id))

    def _param_value(self, link_index: int, name: str, index: int) -> None:
        kind = mav.MAV_PARAM_TYPE_INT32 if name in INT_PARAMS else mav.MAV_PARAM_TYPE_REAL32
        value = self.params[name]
        codec = self.links[link_index].codec
        self._send(link_index, codec.param_value_encode(name.encode(), float(value), kind, len(self.params), index))

    def _on_mission_request_list(self, link_index: int, message: Any, now: float) -> None:
        if message.target_system in (0, self.sysid):
            codec = self.links[link_index].codec
            self._send(
                link_index,
                codec.mission_count_encode(
                    message.get_srcSystem(), message.get_srcComponent(), 0, message.mission_type
                ),
            )

    def _on_ping(self, link_index: int, message: Any, now: float) -> None:
        if message.target_system == 0 and message.target_component == 0:
            codec = self.links[link_index].codec
            self._send(
                link_index,
                codec.ping_encode(message.time_usec, message.seq, message.get_srcSystem(), message.get_srcComponent()),
            )

    def _on_timesync(self, link_index: int, message: Any, now: float) -> None:
        if message.tc1 == 0:
            codec = self.links[link_index].codec
            self._send(link_index, codec.timesync_encode(self._boot_ns(now), message.ts1))
        else:
            self.counters["timesync_replies"] += 1

    def _on_setup_signing(self, link_index: int, message: Any, now: float) -> None:
        if message.target_system not in (0, self.sysid):
            return
        if self.armed:
            self.counters["setup_signing_refused_armed"] += 1
            return
        key = bytes(message.secret_key)
        if not any(key) and message.initial_timestamp == 0:
            self.set_signing_key(None)
        else:
            self.set_signing_key(key, int(message.initial_timestamp))
        self.counters["setup_signing_applied"] += 1

    def _on_odometry(self, link_index: int, message: Any, now: float) -> None:
        """External vision: fused (EKF2_EV_CTRL > 0) only for estimator types 0-3 and frames 1/4/20/21."""
        if message.estimator_type not in EV_ESTIMATOR_TYPES:
            self.counters["odometry_not_fused_estimator_type"] += 1
            return
        if message.frame_id not in EV_POSE_FRAMES:
            self.counters["odometry_position_ignored_frame"] += 1
            return
        values = [message.x, message.y, message.z, *message.q]
        norm = math.sqrt(sum(c * c for c in message.q))
        if not all(math.isfinite(v) for v in values) or abs(norm - 1.0) > 1e-5:
            self.counters["odometry_rejected"] += 1
            return
        self.counters["odometry_accepted"] += 1
        if int(self.params["EKF2_EV_CTRL"]) & 0b11:  # horizontal or vertical position fusion enabled
            self.external_vision_s = now

    def _on_att_pos_mocap(self, link_index: int, message: Any, now: float) -> None:
        self.counters["att_pos_mocap_not_fused"] += 1  # EKF2 does not subscribe to vehicle_mocap_odometry

    @property
    def position_estimate(self) -> bool:
        """A local position estimate exists: the simulator's own (GPS-like) or fused external vision."""
        return self.has_own_position or self._ev_fresh

    @property
    def _ev_fresh(self) -> bool:
        return self._last_now - self.external_vision_s < EV_TIMEOUT_S

    # -- commander --------------------------------------------------------------------------------

    def _offboard_signal(self, now: float) -> bool:
        return now - self.offboard_signal_s < self.params["COM_OF_LOSS_T"]

    def _can_run(self, mode: Mode, now: float) -> bool:
        if mode.needs_manual_input:
            return False  # no RC or joystick is ever connected to the simulator
        if mode.needs_local_position and not self.position_estimate:
            return False
        if mode is Mode.OFFBOARD:
            return self._offboard_signal(now)
        return mode is not Mode.MISSION

    def _arm_refusal(self, now: float) -> str | None:
        mode = self.effective
        if mode is Mode.OFFBOARD and not self._offboard_signal(now):
            return "Arming denied: No offboard signal"
        if mode.needs_manual_input:
            return "Arming denied: No manual control input"
        if mode.needs_local_position and not self.position_estimate:
            return "Arming denied: No valid position estimate"
        if mode in (Mode.LAND, Mode.RTL, Mode.DESCEND, Mode.TERMINATION, Mode.MISSION):
            return f"Arming denied: not possible in {mode.name}"
        if int(self.params["NAV_DLL_ACT"]) > 0 and self._gcs_lost(now):
            return "Arming denied: No connection to the GCS"
        return None

    def _arm_disarm(self, p1: float, p2: float, now: float) -> int | None:
        value = round(p1) if math.isfinite(p1) else -1
        forced = math.isfinite(p2) and round(p2) == FORCE_MAGIC
        if value == 1:
            if self.armed:
                return int(mav.MAV_RESULT_ACCEPTED)
            refusal = self._arm_refusal(now)  # the force value never bypasses checks for MAVLink commands
            if refusal is not None:
                self._statustext(refusal)
                self.counters["arming_denied"] += 1
                return int(mav.MAV_RESULT_TEMPORARILY_REJECTED)
            self._arm(now)
            return int(mav.MAV_RESULT_ACCEPTED)
        if value == 0:
            if not self.armed:
                return int(mav.MAV_RESULT_ACCEPTED)
            if not self.view.landed and not forced:
                self._statustext("Disarming denied: not landed")
                return int(mav.MAV_RESULT_TEMPORARILY_REJECTED)
            self._disarm(now, killed=forced and not self.view.landed)
            return int(mav.MAV_RESULT_ACCEPTED)
        self.counters["arm_param_unsupported"] += 1
        return None  # PX4 logs "Unsupported ARM_DISARM param" and sends no ACK

    def _arm(self, now: float) -> None:
        self.armed, self.armed_s, self.took_off, self.killed = True, now, False, False
        self.home_ned_m = self.view.position_ned_m.copy()
        self.counters["armed"] += 1

    def _disarm(self, now: float, killed: bool = False) -> None:
        self.armed = False
        self.killed = killed
        self.failsafe_since_s = None
        self.effective = self.intended
        self.counters["killed" if killed else "disarmed"] += 1

    def _set_mode(self, base_mode: float, main: float, sub: float, now: float) -> int:
        if (
            not all(math.isfinite(v) for v in (base_mode, main, sub))
            or not int(base_mode) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        ):
            return int(mav.MAV_RESULT_TEMPORARILY_REJECTED)
        mode = mode_from_numbers(int(main), int(sub))
        if mode is None:
            return int(mav.MAV_RESULT_TEMPORARILY_REJECTED)
        if self.armed and mode is not Mode.LAND and not self._can_run(mode, now):
            self._statustext(f"{mode.name} mode cannot run")
            return int(mav.MAV_RESULT_TEMPORARILY_REJECTED)
        self._enter(mode, now)
        return int(mav.MAV_RESULT_ACCEPTED)

    def _enter(self, mode: Mode, now: float) -> None:
        self.intended = mode
        self.failsafe_since_s = None
        self._set_effective(mode, now)

    def _set_effective(self, mode: Mode, now: float) -> None:
        if mode is not self.effective:
            self.effective = mode
            self.mode_entered_s = now
            self.mode_anchor = self.view.position_ned_m.copy()
            # PX4's navigator does not fly RTL from the ground ("for safety reasons"): it idles there
            # and the auto-disarm takes it; climbing to RTL_RETURN_ALT from a pad is not PX4.
            self._rtl_phase = "idle" if mode is Mode.RTL and self.view.landed else "climb"
            if self._rtl_phase == "idle":
                self._statustext("RTL: already landed, not executing", mav.MAV_SEVERITY_INFO)
            self.counters[f"mode:{mode.name}"] += 1

    def _failsafe_mode(self, now: float) -> Mode:
        """The mode PX4's failsafe flies on offboard loss, with its defaults and fallback chain."""
        action = int(self.params["COM_OBL_RC_ACT"])
        table = {3: Mode.RTL, 4: Mode.LAND, 5: Mode.HOLD, 6: Mode.TERMINATION}
        if action in (0, 1, 2):  # Position/Altitude/Stabilized need RC, which is lost too: NAV_RCL_ACT
            rc_action = int(self.params["NAV_RCL_ACT"])
            wanted = {1: Mode.HOLD, 2: Mode.RTL, 3: Mode.LAND, 5: Mode.TERMINATION}.get(rc_action, Mode.HOLD)
            if rc_action == 6:
                return Mode.TERMINATION if not self.view.landed else Mode.HOLD
        elif action == 7:
            return Mode.TERMINATION
        else:
            wanted = table.get(action, Mode.HOLD)
        delayed = wanted in (Mode.RTL, Mode.LAND) and self.failsafe_since_s is not None
        if delayed and now - self.failsafe_since_s < self.params["COM_FAIL_ACT_T"]:  # type: ignore[operator]
            wanted = Mode.HOLD
        start = FALLBACK_CHAIN.index(wanted) if wanted in FALLBACK_CHAIN else 0
        for mode in FALLBACK_CHAIN[start:]:
            if self._can_run(mode, now) or mode in (Mode.DESCEND, Mode.TERMINATION):
                return mode
        return Mode.DESCEND

    def _update_commander(self, now: float) -> None:
        view = self.view
        if view.landed:
            if self.landed_since_s is None:
                self.landed_since_s = now
        else:
            self.landed_since_s = None
            if self.armed:
                self.took_off = True
        if self.armed and self.intended is Mode.OFFBOARD:
            if self._offboard_signal(now):
                if self.failsafe_since_s is not None:
                    self.counters["failsafe_cleared"] += 1
                self.failsafe_since_s = None
                self._set_effective(Mode.OFFBOARD, now)
            else:
                if self.failsafe_since_s is None:
                    self.failsafe_since_s = now
                    self.counters["offboard_lost"] += 1
                    self._statustext("Failsafe: no offboard signal")
                self._set_effective(self._failsafe_mode(now), now)
        self._update_data_link(now)
        if self.armed and self.effective is Mode.TERMINATION:
            self._disarm(now, killed=True)
        if self.armed and self.landed_since_s is not None:
            landed_for = now - self.landed_since_s
            if (
                not self.took_off
                and now - self.armed_s > self.params["COM_DISARM_PRFLT"]
                and landed_for > self.params["COM_DISARM_PRFLT"]
            ):
                self._disarm(now)
                self.counters["auto_disarm_preflight"] += 1
            elif self.took_off and landed_for > self.params["COM_DISARM_LAND"]:
                self._disarm(now)
                self.counters["auto_disarm_landed"] += 1
        if self.armed and self.effective is Mode.TAKEOFF and self.mode_anchor is not None:
            target = self.home_ned_m[2] - self.params["MIS_TAKEOFF_ALT"]
            if view.position_ned_m[2] <= target + 0.1:
                self._enter(Mode.HOLD, now)

    def _gcs_lost(self, now: float) -> bool:
        return now - self.last_gcs_heartbeat_s > self.params["COM_DL_LOSS_T"]

    def _update_data_link(self, now: float) -> None:
        """NAV_DLL_ACT (default 0: disabled) on GCS heartbeat loss; ignored while landing."""
        action = int(self.params["NAV_DLL_ACT"])
        if action == 0 or not self.armed or self.effective in (Mode.LAND, Mode.DESCEND) or not self._gcs_lost(now):
            return
        if self.counters["gcs_lost_actions"] and self.intended is not Mode.OFFBOARD and self.effective is self.intended:
            return
        self.counters["gcs_lost_actions"] += 1
        if action == 6:
            self._disarm(now, killed=not self.view.landed)
            return
        wanted = {1: Mode.HOLD, 2: Mode.RTL, 3: Mode.LAND, 5: Mode.TERMINATION}.get(action, Mode.HOLD)
        start = FALLBACK_CHAIN.index(wanted)
        mode = next(
            (m for m in FALLBACK_CHAIN[start:] if self._can_run(m, now) or m in (Mode.DESCEND, Mode.TERMINATION)),
            Mode.DESCEND,
        )
        self._statustext("Failsafe: no connection to the GCS")
        self._enter(mode, now)

    def update_vehicle(self, view: VehicleView, now: float) -> None:
        """The estimator's view after a physics step (truth here)."""
        self.view = view
        self._last_now = now
        self._update_commander(now)

    def demand(self, now: float) -> Demand:
        """What the onboard controllers must fly now."""
        if not self.armed:
            return _OFF
        mode, view = self.effective, self.view
        if mode is Mode.OFFBOARD:
            return self.last_setpoint if self.last_setpoint is not None else _OFF
        yaw = float(yaw_from_quaternion(view.q_wxyz))
        anchor = self.mode_anchor if self.mode_anchor is not None else view.position_ned_m
        land_speed = self.params["MPC_LAND_SPEED"]
        if mode is Mode.HOLD:
            return Demand(DemandKind.POSITION, target_ned_m=anchor, yaw_rad=yaw)
        if mode is Mode.TAKEOFF:
            target = np.array([anchor[0], anchor[1], self.home_ned_m[2] - self.params["MIS_TAKEOFF_ALT"]])
            return Demand(DemandKind.POSITION, target_ned_m=target, yaw_rad=yaw)
        if mode is Mode.LAND:
            return Demand(DemandKind.DESCEND, target_ned_m=anchor, yaw_rad=yaw, descent_m_s=land_speed)
        if mode is Mode.RTL:
            return self._rtl_demand(yaw, land_speed)
        if mode is Mode.DESCEND:
            return Demand(DemandKind.DESCEND, target_ned_m=None, yaw_rad=yaw, descent_m_s=land_speed)
        return Demand(DemandKind.DESCEND, target_ned_m=None, yaw_rad=yaw, descent_m_s=land_speed)

    def _rtl_demand(self, yaw: float, land_speed: float) -> Demand:
        p, home = self.view.position_ned_m, self.home_ned_m
        altitude = home[2] - max(self.params["RTL_RETURN_ALT"], home[2] - p[2])
        if self._rtl_phase == "climb" and p[2] <= altitude + 0.5:
            self._rtl_phase = "return"
        if self._rtl_phase == "return" and np.linalg.norm(p[:2] - home[:2]) < 0.5:
            self._rtl_phase = "land"
        if self._rtl_phase == "idle":
            return Demand(DemandKind.DESCEND, target_ned_m=p.copy(), yaw_rad=yaw, descent_m_s=land_speed)
        if self._rtl_phase == "climb":
            return Demand(DemandKind.POSITION, target_ned_m=np.array([p[0], p[1], altitude]), yaw_rad=yaw)
        if self._rtl_phase == "return":
            return Demand(DemandKind.POSITION, target_ned_m=np.array([home[0], home[1], altitude]), yaw_rad=yaw)
        return Demand(DemandKind.DESCEND, target_ned_m=home, yaw_rad=yaw, descent_m_s=land_speed)

    # -- output ---------------------------------------------------------------------------------

    def _boot_ms(self, now: float) -> int:
        return int((now - self.boot_s) * 1000) & 0xFFFFFFFF

    def _boot_ns(self, now: float) -> int:
        return max(1, int((now - self.boot_s) * 1e9))

    def base_mode(self) -> int:
        """HEARTBEAT.base_mode: custom flag always, armed, auto/guided/stabilize as PX4 sets them."""
        value = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            value |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        if self.effective.is_auto:
            value |= (
                mav.MAV_MODE_FLAG_AUTO_ENABLED | mav.MAV_MODE_FLAG_GUIDED_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
            )
        elif (
            self.effective is Mode.OFFBOARD
            and self.last_setpoint is not None
            and self.last_setpoint.kind is DemandKind.ATTITUDE
        ):
            value |= mav.MAV_MODE_FLAG_STABILIZE_ENABLED
        elif self.effective in (Mode.POSCTL, Mode.ALTCTL, Mode.STABILIZED, Mode.MANUAL):
            value |= mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
        return int(value)

    def system_status(self) -> int:
        """HEARTBEAT.system_status: standby, active, critical (failsafe) or termination."""
        if self.killed:
            return int(mav.MAV_STATE_FLIGHT_TERMINATION)
        if not self.armed:
            return int(mav.MAV_STATE_STANDBY)
        return int(mav.MAV_STATE_CRITICAL if self.failsafe_since_s is not None else mav.MAV_STATE_ACTIVE)

    def get_timer(self) -> float:
        """When ``handle_timer`` must next run."""
        due = [self._next_heartbeat_s]
        due += [t for link in self.links for t in link.next_due_s.values()]
        return min(due)

    def handle_timer(self, now: float) -> None:
        """Send the heartbeat and every stream that is due."""
        if now >= self._next_heartbeat_s:
            self._next_heartbeat_s += (
                1.0 if now - self._next_heartbeat_s < 1.0 else math.ceil(now - self._next_heartbeat_s)
            )
            self._broadcast(
                lambda codec: codec.heartbeat_encode(
                    mav.MAV_TYPE_QUADROTOR,
                    mav.MAV_AUTOPILOT_PX4,
                    self.base_mode(),
                    self.effective.custom_mode,
                    self.system_status(),
                )
            )
        for index, link in enumerate(self.links):
            for msg_id, interval in link.intervals_s.items():
                due = link.next_due_s.setdefault(msg_id, now)
                if now >= due:
                    link.next_due_s[msg_id] = due + interval if now - due < interval else now + interval
                    self._send_message(index, msg_id, now)

    def _set_interval(self, link_index: int, msg_id: float, interval_us: float, now: float) -> int:
        link = self.links[link_index]
        if not math.isfinite(msg_id) or not math.isfinite(interval_us):
            return int(mav.MAV_RESULT_FAILED)
        msg = int(msg_id)
        if msg not in self._encoders():
            return int(mav.MAV_RESULT_FAILED)
        if interval_us < 0:
            link.intervals_s.pop(msg, None)
            link.next_due_s.pop(msg, None)
        else:
            defaults = ONBOARD_STREAMS_HZ if link.onboard else NORMAL_STREAMS_HZ
            hz = defaults.get(msg, 1.0) if interval_us == 0 else 1e6 / max(interval_us, 1000.0)
            link.intervals_s[msg] = 1.0 / hz
            link.next_due_s[msg] = now
        return int(mav.MAV_RESULT_ACCEPTED)

    def _send_message(self, link_index: int, msg_id: int, now: float, requested: bool = False) -> bool:
        encoder = self._encoders().get(msg_id)
        if encoder is None:
            return False
        message = encoder(self.links[link_index].codec, now)
        if message is None:
            return False
        self._send(link_index, message)
        return True

    def _encoders(self) -> dict[int, Callable[[mav.MAVLink, float], Any]]:
        return {
            mav.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._attitude_quaternion,
            mav.MAVLINK_MSG_ID_ATTITUDE_TARGET: self._attitude_target,
            mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position,
            mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position,
            mav.MAVLINK_MSG_ID_HIGHRES_IMU: self._highres_imu,
            mav.MAVLINK_MSG_ID_ODOMETRY: self._odometry,
            mav.MAVLINK_MSG_ID_TIMESYNC: lambda codec, now: codec.timesync_encode(0, self._boot_ns(now)),
            mav.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            mav.MAVLINK_MSG_ID_BATTERY_STATUS: self._battery_status,
            mav.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
            mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
            mav.MAVLINK_MSG_ID_HEARTBEAT: lambda codec, now: codec.heartbeat_encode(
                mav.MAV_TYPE_QUADROTOR,
                mav.MAV_AUTOPILOT_PX4,
                self.base_mode(),
                self.effective.custom_mode,
                self.system_status(),
            ),
        }

    def _attitude(self, codec: mav.MAVLink, now: float) -> Any:
        roll, pitch, yaw = (float(a) for a in euler_from_quaternion(self.view.q_wxyz))
        w = self.view.rates_frd_rad_s
        return codec.attitude_encode(self._boot_ms(now), roll, pitch, yaw, w[0], w[1], w[2])

    def _attitude_quaternion(self, codec: mav.MAVLink, now: float) -> Any:
        q, w = self.view.q_wxyz, self.view.rates_frd_rad_s
        return codec.attitude_quaternion_encode(self._boot_ms(now), q[0], q[1], q[2], q[3], w[0], w[1], w[2], [0.0] * 4)

    def _attitude_target(self, codec: mav.MAVLink, now: float) -> Any:
        s = self.last_setpoint
        if s is None:
            return None
        q = s.q_wxyz if s.kind is DemandKind.ATTITUDE else np.zeros(4)
        thrust = s.thrust_norm if s.kind is DemandKind.ATTITUDE else 0.0
        return codec.attitude_target_encode(self._boot_ms(now), 0, list(q), *s.rates_frd_rad_s.tolist(), thrust)

    def _local_position(self, codec: mav.MAVLink, now: float) -> Any:
        if not self.position_estimate:
            return None
        p, v = self.view.position_ned_m, self.view.velocity_ned_m_s
        return codec.local_position_ned_encode(self._boot_ms(now), p[0], p[1], p[2], v[0], v[1], v[2])

    def _global_position(self, codec: mav.MAVLink, now: float) -> Any:
        if not self.position_estimate:
            return None
        p, v = self.view.position_ned_m, self.view.velocity_ned_m_s
        lat = HOME_LAT_DEG + math.degrees(p[0] / EARTH_RADIUS_M)
        lon = HOME_LON_DEG + math.degrees(p[1] / (EARTH_RADIUS_M * math.cos(math.radians(HOME_LAT_DEG))))
        heading = int(math.degrees(float(yaw_from_quaternion(self.view.q_wxyz))) % 360 * 100)
        altitude_mm = int((HOME_ALT_M - p[2]) * 1000)
        relative_mm = int((self.home_ned_m[2] - p[2]) * 1000)
        velocity_cm_s = [int(c * 100) for c in v]
        return codec.global_position_int_encode(
            self._boot_ms(now), int(lat * 1e7), int(lon * 1e7), altitude_mm, relative_mm, *velocity_cm_s, heading
        )

    def _highres_imu(self, codec: mav.MAVLink, now: float) -> Any:
        a, w = self.view.accel_frd_m_s2, self.view.rates_frd_rad_s
        altitude = HOME_ALT_M - self.view.position_ned_m[2]
        mag = (0.2, 0.0, 0.4)  # gauss, a plausible field for the home location
        return codec.highres_imu_encode(
            int((now - self.boot_s) * 1e6), *a, *w, *mag, 1013.25, 0.0, altitude, 25.0, 0b111111111111
        )

    def _odometry(self, codec: mav.MAVLink, now: float) -> Any:
        if not self.position_estimate:
            return None
        p, q, w = self.view.position_ned_m, self.view.q_wxyz, self.view.rates_frd_rad_s
        r = rotation_from_unit_quaternion(q)
        v_body = r.T @ self.view.velocity_ned_m_s
        nan21 = [math.nan] + [0.0] * 20
        return codec.odometry_encode(
            int((now - self.boot_s) * 1e6), mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_BODY_FRD, p[0], p[1], p[2], list(q),
            v_body[0], v_body[1], v_body[2], w[0], w[1], w[2], nan21, nan21, 0, mav.MAV_ESTIMATOR_TYPE_VIO, 100,
        )  # fmt: skip

    def _sys_status(self, codec: mav.MAVLink, now: float) -> Any:
        sensors = (
            mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
        )
        sensors |= mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
        if self.position_estimate:
            sensors |= mav.MAV_SYS_STATUS_SENSOR_GPS
        health = sensors | (mav.MAV_SYS_STATUS_PREARM_CHECK if self._arm_refusal(now) is None else 0)
        present = sensors | mav.MAV_SYS_STATUS_PREARM_CHECK
        load_permille, voltage_mv, current_ca, remaining_pct = 150, 16200, 1000, 90
        return codec.sys_status_encode(
            present, present, health, load_permille, voltage_mv, current_ca, remaining_pct, 0, 0, 0, 0, 0, 0
        )

    def _extended_sys_state(self, codec: mav.MAVLink, now: float) -> Any:
        if self.view.landed:
            state = mav.MAV_LANDED_STATE_ON_GROUND
        elif self.effective is Mode.TAKEOFF:
            state = mav.MAV_LANDED_STATE_TAKEOFF
        elif self.effective in (Mode.LAND, Mode.DESCEND):
            state = mav.MAV_LANDED_STATE_LANDING
        else:
            state = mav.MAV_LANDED_STATE_IN_AIR
        return codec.extended_sys_state_encode(mav.MAV_VTOL_STATE_UNDEFINED, state)

    def _battery_status(self, codec: mav.MAVLink, now: float) -> Any:
        return codec.battery_status_encode(0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LIPO, 2500,
                                           [4050] * 4 + [65535] * 6, 1000, -1, -1, 90)  # fmt: skip

    def _home_position(self, codec: mav.MAVLink, now: float) -> Any:
        h = self.home_ned_m
        return codec.home_position_encode(
            int(HOME_LAT_DEG * 1e7),
            int(HOME_LON_DEG * 1e7),
            int((HOME_ALT_M - h[2]) * 1000),
            h[0],
            h[1],
            h[2],
            [1.0, 0, 0, 0],
            0,
            0,
            0,
        )

    def _autopilot_version(self, codec: mav.MAVLink, now: float) -> Any:
        caps = 0
        for name in ("MISSION_FLOAT", "PARAM_FLOAT", "MISSION_INT", "COMMAND_INT", "PARAM_ENCODE_BYTEWISE", "FTP",
                     "SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED", "FLIGHT_TERMINATION", "MAVLINK2",
                     "MISSION_FENCE", "MISSION_RALLY"):  # fmt: skip
            caps |= getattr(mav, f"MAV_PROTOCOL_CAPABILITY_{name}")
        version = (1 << 24) | (16 << 16) | (0 << 8) | 0xFF  # 1.16.0, release
        return codec.autopilot_version_encode(
            caps, version, version, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0x26AC, 0x0011, self.sysid, [0] * 18
        )
