"""The autopilot-neutral half of a simulated vehicle's MAVLink endpoint: sans-IO.

Feed ``receive_datagram(link, data, addr, now)`` and ``update_vehicle(view, now)``, call
``handle_timer(now)`` when ``get_timer()`` says, send what ``datagrams_to_send()`` returns, and
fly what ``demand(now)`` says. A personality (``px4.Px4Endpoint``, ``ardupilot.ArduCopterEndpoint``)
subclasses ``MavlinkEndpoint`` and supplies what differs between autopilots: the heartbeat, the
commander (modes, arming, failsafes), the command and setpoint handlers, the parameter table and
its encoding, the stream rates.

What lives here, because PX4 and ArduPilot do it alike on the wire:
  * Links: each has a local port, a default remote, and a partner fixed by the first datagram
    that arrives; replies go to the partner, or to the default remote before one is known.
    MAVLink 2 throughout; with a signing key every outgoing frame is signed and only signed
    frames are accepted, except the personality's unsigned exceptions. Messages from other
    systems are relayed to the other links (MAVLink routing; PX4's ``-f``).
  * Streams: each link has a table of message intervals (the personality's onboard or normal
    rates), changed by MAV_CMD_SET_MESSAGE_INTERVAL; MAV_CMD_REQUEST_MESSAGE sends one.
  * The parameter protocol, with the personality's integer encoding: byte-wise (PX4: the
    integer's bytes in the float field) or C-cast (ArduPilot: the number as a float).
  * PING, TIMESYNC, SETUP_SIGNING (refused while armed), and COMMAND_LONG/COMMAND_INT unpacking.
  * The services a simulator lacks, answered at once rather than left to time out: an empty
    mission store (downloads list nothing, uploads are refused), no MAVLink FTP (NAK).
  * What it never does: ACK a command not addressed to it, act on a sender using its own
    sysid/compid, raise on any input (bad bytes are counted in ``counters``).
"""

from __future__ import annotations

import math
import struct
from abc import ABC, abstractmethod
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, ClassVar

import numpy as np
from pymavlink.dialects.v20 import common as mav

from mhg_common.mavlink_fixed import FixedLayout, decode_fixed, fixed_layout
from mhg_common.mavlink_frames import FrameHeader, split_frames
from mhg_common.mavlink_signing import Rejection, SigningState
from vehicle_sim.autopilot import telemetry
from vehicle_sim.autopilot.demand import Demand, VehicleView
from vehicle_sim.model import FloatArray

Address = tuple[str, int]
EXTERNAL_VISION_TIMEOUT_S = 0.5
"""How long a fused external-vision position keeps the estimate (EKF2's and EKF3's fusion timeouts)."""
SETPOINT_HANDOVERS_KEPT = 64
"""How many changes of setpoint sender the endpoint remembers (the link report lists them)."""
SETPOINT_SOURCE_WINDOW_S = 1.0
"""How long a setpoint's sender counts as streaming (PX4's COM_OF_LOSS_T default)."""
FTP_NAK, FTP_ERROR_UNKNOWN_COMMAND = 129, 7  # mavlink.io/en/services/ftp.html: opcodes and error codes
Encoder = Callable[[mav.MAVLink, float], Any]


class ParamEncoding(Enum):
    """How an integer parameter travels in PARAM_VALUE's and PARAM_SET's float field."""

    BYTEWISE = "bytewise"
    """The int32's four bytes in the float (PX4; MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)."""
    C_CAST = "c-cast"
    """The integer's value as a float (ArduPilot; MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)."""


def int_as_float_bytes(value: int) -> float:
    """The float whose four bytes are ``value``'s int32 bytes (byte-wise encoding; may be NaN)."""
    return float(struct.unpack("<f", struct.pack("<i", value))[0])


def float_bytes_as_int(value: float) -> int:
    """The int32 whose bytes are ``value``'s float32 bytes (decodes byte-wise encoding)."""
    return int(struct.unpack("<i", struct.pack("<f", value))[0])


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
    """(sysid, compid) of every sender heard on the link."""


class _Sink:
    """pymavlink wants a file to write to; this one collects nothing (we pack explicitly)."""

    def write(self, data: bytes) -> None:
        del data


_FIXED = {c.id: fixed_layout(c) for c in (mav.MAVLink_set_attitude_target_message, mav.MAVLink_odometry_message)}
"""The gateway's hot messages (setpoints at 32 a second, vision riding with them), decoded without
pymavlink's parser (mhg_common.mavlink_fixed): in a 32-vehicle fleet, pymavlink's parser was a
tenth of vehicle_sim's CPU."""


class _FixedMessage:
    """A fast-decoded frame with the part of pymavlink's message interface the endpoint and its
    handlers read: the fields as attributes, the sender, the type, the frame's bytes."""

    __slots__ = ("_fields", "_layout", "_raw", "_src")

    def __init__(self, fields: Any, layout: FixedLayout, src: tuple[int, int], raw: bytes) -> None:
        self._fields, self._layout, self._src, self._raw = fields, layout, src, raw

    def __getattr__(self, name: str) -> Any:
        return getattr(self._fields, name)

    def get_type(self) -> str:
        return str(self._layout.name)

    def get_msgId(self) -> int:
        return int(self._layout.msgid)

    def get_srcSystem(self) -> int:
        return self._src[0]

    def get_srcComponent(self) -> int:
        return self._src[1]

    def get_msgbuf(self) -> bytes:
        return self._raw


@dataclass(slots=True)
class _Outgoing:
    link: int
    data: bytes
    address: Address


class MavlinkEndpoint(ABC):
    """One vehicle's MAVLink endpoint; subclasses are the autopilot personalities."""

    default_params: ClassVar[dict[str, float]] = {}
    """The parameter table with its defaults; names not in it are refused."""
    int_params: ClassVar[frozenset[str]] = frozenset()
    """Parameters of type INT32 (the rest are REAL32)."""
    sysid_param: ClassVar[str] = ""
    """The parameter that holds the vehicle's system id."""
    param_encoding: ClassVar[ParamEncoding] = ParamEncoding.BYTEWISE
    onboard_streams_hz: ClassVar[dict[int, float]] = {}
    """Stream rates on a link to an onboard computer (the gateway)."""
    normal_streams_hz: ClassVar[dict[int, float]] = {}
    """Stream rates on a link to a ground station."""
    unsigned_allowed: ClassVar[frozenset[int]] = frozenset((mav.MAVLINK_MSG_ID_HEARTBEAT,))
    """Message ids accepted unsigned while signing is on."""

    def __init__(
        self,
        sysid: int,
        links: list[tuple[str, bool, Address]],
        now: float,
        signing_key: bytes | None = None,
        params: dict[str, float] | None = None,
        wall_clock_10us: Callable[[], int] | None = None,
        on_output: Callable[[], None] | None = None,
        gravity_m_s2: float = 9.80665,
        position_estimate: bool = True,
    ) -> None:
        """``on_output`` is called whenever a frame is queued for ``datagrams_to_send``, so the
        caller can schedule the send without polling every endpoint; ``gravity_m_s2`` is what the
        accelerometer reads at rest before the first physics step; ``position_estimate``: the
        vehicle has its own (GPS-like) position; without it only fused external vision gives one."""
        if not 1 <= sysid <= 254:
            raise ValueError(f"sysid must be 1..254, got {sysid}")
        self.sysid = sysid
        self.boot_s = now
        self.has_own_position = position_estimate
        self.external_vision_s = -math.inf
        """When the estimator last fused an external-vision position (the personality says when)."""
        self.params = dict(self.default_params)
        self.params[self.sysid_param] = float(sysid)
        self.params.update(params or {})
        self.links = [self._make_link(name, onboard, remote, i) for i, (name, onboard, remote) in enumerate(links)]
        self.counters: Counter[str] = Counter()
        self._out: list[_Outgoing] = []
        self._on_output = on_output
        self._signing: SigningState | None = None
        self._wall_clock_10us = wall_clock_10us
        if signing_key is not None:
            self.set_signing_key(signing_key)
        self.armed = False
        self.view = VehicleView.at_rest(gravity_m_s2)
        self.home_ned_m = np.zeros(3)
        self._last_now = now
        self._next_heartbeat_s = now
        self._setpoint_heard_s: dict[tuple[int, int], float] = {}
        self._last_setpoint_source: tuple[int, int] | None = None
        self._last_setpoint_s = -math.inf
        self.setpoint_handovers: deque[tuple[float, tuple[int, int], tuple[int, int], float]] = deque(
            maxlen=SETPOINT_HANDOVERS_KEPT
        )
        """(when, from, to, the gap since the previous setpoint) for each change of sender, newest last."""
        self.attitude_setpoint: tuple[FloatArray, float, float] | None = None
        """The last attitude setpoint flown (body-to-NED rotation, normalised thrust, when): from the onboard
        position loop or an offboard attitude setpoint; a rate setpoint leaves it as it was."""
        self._encoders = self._make_encoders()

    # -- what a personality supplies ----------------------------------------------------------

    @abstractmethod
    def heartbeat(self, codec: mav.MAVLink) -> Any:
        """This vehicle's HEARTBEAT now."""

    @abstractmethod
    def update_vehicle(self, view: VehicleView, now: float) -> None:
        """The estimator's view after a physics step (truth here)."""

    @abstractmethod
    def demand(self, now: float) -> Demand:
        """What the onboard controllers must fly now."""

    def attitude_setpoint_flown(self, r_body_to_ned: FloatArray, thrust_norm: float, now: float) -> None:
        """The onboard controllers flew towards this attitude setpoint at ``now`` (kept as the
        rotation the position loop made, each control step; converted only when reported)."""
        self.attitude_setpoint = (r_body_to_ned, thrust_norm, now)

    @property
    def position_estimate(self) -> bool:
        """The estimator has a local position (the position streams need one): the simulator's own
        (GPS-like), or external vision fused less than ``EXTERNAL_VISION_TIMEOUT_S`` ago."""
        return self.has_own_position or self._last_now - self.external_vision_s < EXTERNAL_VISION_TIMEOUT_S

    def _vehicle_command(self, link_index: int, message: Any, command: int, p: list[float], now: float) -> bool:
        """Handle a command the endpoint does not (ACK it); False: unsupported."""
        return False

    def _command_long_refused(self, params: list[float]) -> bool:
        """A COMMAND_LONG to DENY before handling (PX4: one that looks like a COMMAND_INT mistake)."""
        return False

    def _make_encoders(self) -> dict[int, Encoder]:
        """Message id -> encoder (None when there is nothing to say); built once per endpoint."""

        def when_positioned(encode: Encoder) -> Encoder:
            return lambda codec, now: encode(codec, now) if self.position_estimate else None

        return {
            mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: when_positioned(
                lambda codec, now: telemetry.local_position(codec, self.view, self._boot_ms(now))
            ),
            mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: when_positioned(
                lambda codec, now: telemetry.global_position(codec, self.view, self.home_ned_m, self._boot_ms(now))
            ),
            mav.MAVLINK_MSG_ID_ODOMETRY: when_positioned(
                lambda codec, now: telemetry.odometry(codec, self.view, self._boot_us(now))
            ),
            mav.MAVLINK_MSG_ID_HOME_POSITION: lambda codec, now: telemetry.home_position(codec, self.home_ned_m),
            mav.MAVLINK_MSG_ID_HEARTBEAT: lambda codec, now: self.heartbeat(codec),
            mav.MAVLINK_MSG_ID_ATTITUDE: lambda codec, now: telemetry.attitude(codec, self.view, self._boot_ms(now)),
            mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: lambda codec, now: telemetry.attitude_quaternion(
                codec, self.view, self._boot_ms(now)
            ),
            mav.MAVLINK_MSG_ID_HIGHRES_IMU: lambda codec, now: telemetry.highres_imu(
                codec, self.view, self._boot_us(now)
            ),
            mav.MAVLINK_MSG_ID_TIMESYNC: lambda codec, now: codec.timesync_encode(0, self._boot_ns(now)),
            mav.MAVLINK_MSG_ID_BATTERY_STATUS: lambda codec, now: telemetry.battery_status(codec),
        }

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
        rates = self.onboard_streams_hz if onboard else self.normal_streams_hz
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
        frames = split_frames(data)
        if frames is None:
            self.counters["bad_datagrams"] += 1
            return
        if link.partner is None:
            link.partner = addr
            self.counters["partner_set"] += 1
        self.counters["datagrams_in"] += 1
        for message in self._decoded(link, data, frames):
            if message.get_type() == "BAD_DATA":
                self.counters["bad_frames"] += 1
                continue
            if self._signing is not None:
                rejection = self._signing.check(bytes(message.get_msgbuf()))
                if rejection is not None and not (
                    rejection is Rejection.UNSIGNED and message.get_msgId() in self.unsigned_allowed
                ):
                    self.counters[f"signing_rejected:{rejection.value}"] += 1
                    continue
            self._dispatch(link_index, message, now)

    def _decoded(self, link: Link, data: bytes, frames: list[FrameHeader]) -> list[Any]:
        """The datagram's messages in order: the hot ones (``_FIXED``) unpacked from their frames,
        runs of the others through pymavlink's parser; a frame neither takes is BAD_DATA or counted."""
        out: list[Any] = []
        start = 0
        for k, f in enumerate([*frames, None]):
            if f is not None and f.msgid not in _FIXED:
                continue
            end = frames[k - 1].end if k else 0
            if k > start:  # the run of frames before this one, for pymavlink
                try:
                    out += link.decoder.parse_buffer(data[frames[start].start : end]) or []
                except mav.MAVError as err:  # pymavlink raises this for frames it cannot take even when robust
                    self.counters["bad_frames"] += 1
                    self.counters[f"bad_frames:{type(err).__name__}"] += 1
            if f is None:
                break
            start = k + 1
            fields = decode_fixed(data, f, _FIXED[f.msgid])
            if fields is None:
                self.counters["bad_frames"] += 1
                continue
            out.append(_FixedMessage(fields, _FIXED[f.msgid], (f.sysid, f.compid), data[f.start : f.end]))
        return out

    def _dispatch(self, link_index: int, message: Any, now: float) -> None:
        src = (message.get_srcSystem(), message.get_srcComponent())
        if src == (self.sysid, 1):
            self.counters["dropped_own_id"] += 1
            return
        self.links[link_index].seen_senders.add(src)
        self.counters["messages_in"] += 1
        kind = message.get_type()
        handler = getattr(self, f"_on_{kind.lower()}", None)
        if handler is None:
            self.counters[f"ignored:{kind}"] += 1
            return
        handler(link_index, message, now)
        self._forward(link_index, message)

    def _forward(self, link_index: int, message: Any) -> None:
        """Relay other systems' messages to the other links (PX4's -f, ArduPilot's routing)."""
        if message.get_srcSystem() == self.sysid or message.get_type() == "SETUP_SIGNING":
            return
        raw = bytes(message.get_msgbuf())
        for i, link in enumerate(self.links):
            if i != link_index and link.partner is not None:
                self._out.append(_Outgoing(i, raw, link.partner))

    def _addressed_to_me(self, target_system: int, target_component: int, any_component: bool = False) -> bool:
        return target_system in (0, self.sysid) and (any_component or target_component in (0, 1))

    # -- who streams setpoints ----------------------------------------------------------------

    def _note_setpoint_source(self, message: Any, now: float) -> None:
        """A setpoint addressed to this vehicle came from (sysid, compid): remembered for
        SETPOINT_SOURCE_WINDOW_S, and two or more senders within it are counted
        (``setpoint_sources_concurrent``, once per setpoint that finds company), so a test of
        several gateways can measure "at most one streamer" where it matters: at the vehicle.
        ``setpoint_source_switches`` counts setpoints whose sender is not the previous one's: a
        clean handover from one gateway to another is one switch, two streamers at once make
        one every few setpoints."""
        source = (message.get_srcSystem(), message.get_srcComponent())
        if self._last_setpoint_source is not None and source != self._last_setpoint_source:
            self.counters["setpoint_source_switches"] += 1
            self.setpoint_handovers.append((now, self._last_setpoint_source, source, now - self._last_setpoint_s))
        self._last_setpoint_source, self._last_setpoint_s = source, now
        self._setpoint_heard_s[source] = now
        recent = self.setpoint_sources(now)
        if len(recent) > 1:
            self.counters["setpoint_sources_concurrent"] += 1
        self.counters["setpoint_sources_max"] = max(self.counters["setpoint_sources_max"], len(recent))

    def setpoint_sources(self, now: float) -> list[tuple[int, int]]:
        """(sysid, compid) of every sender of a setpoint to this vehicle in the last
        SETPOINT_SOURCE_WINDOW_S, oldest first; older ones are forgotten."""
        for source in [s for s, t in self._setpoint_heard_s.items() if now - t > SETPOINT_SOURCE_WINDOW_S]:
            del self._setpoint_heard_s[source]
        return sorted(self._setpoint_heard_s, key=self._setpoint_heard_s.__getitem__)

    # -- commands -------------------------------------------------------------------------------

    def _on_command_long(self, link_index: int, message: Any, now: float) -> None:
        any_component = message.command in (
            mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
            mav.MAV_CMD_REQUEST_PROTOCOL_VERSION,
        )
        if not self._addressed_to_me(message.target_system, message.target_component, any_component):
            self.counters["commands_not_for_us"] += 1
            return
        params = [message.param1, message.param2, message.param3, message.param4,
                  message.param5, message.param6, message.param7]  # fmt: skip
        if self._command_long_refused(params):
            self._ack(link_index, message, mav.MAV_RESULT_DENIED)
            return
        self._command(link_index, message, message.command, params, now)

    def _on_command_int(self, link_index: int, message: Any, now: float) -> None:
        if not self._addressed_to_me(message.target_system, message.target_component):
            self.counters["commands_not_for_us"] += 1
            return
        if message.frame != mav.MAV_FRAME_GLOBAL_INT:
            self._ack(
                link_index, message, 9
            )  # MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME (newer than pymavlink's dialect)
            return
        params = [message.param1, message.param2, message.param3, message.param4,
                  float(message.x), float(message.y), message.z]  # fmt: skip
        self._command(link_index, message, message.command, params, now)

    def _command(self, link_index: int, message: Any, command: int, p: list[float], now: float) -> None:
        if command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._ack(link_index, message, self._set_interval(link_index, p[0], p[1], now))
        elif command == mav.MAV_CMD_REQUEST_MESSAGE:
            sent = math.isfinite(p[0]) and self._send_message(link_index, int(p[0]), now)
            self._ack(link_index, message, mav.MAV_RESULT_ACCEPTED if sent else mav.MAV_RESULT_DENIED)
        elif command == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(link_index, message, mav.MAV_RESULT_ACCEPTED)
            self._send_message(link_index, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION, now)
        elif command == mav.MAV_CMD_GET_HOME_POSITION:
            self._ack(link_index, message, mav.MAV_RESULT_ACCEPTED)
            self._send_message(link_index, mav.MAVLINK_MSG_ID_HOME_POSITION, now)
        elif not self._vehicle_command(link_index, message, command, p, now):
            self._ack(link_index, message, mav.MAV_RESULT_UNSUPPORTED)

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

    # -- parameters -----------------------------------------------------------------------------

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
        """Set a parameter and answer with its value; a refused set is answered with the value
        kept (the parameter protocol's way to say no) when the name exists."""
        name = message.param_id
        if message.target_system not in (0, self.sysid) or name not in self.params:
            self.counters["param_set_refused"] += 1
            return
        value = self._decode_param(name, message.param_type, message.param_value)
        if value is None:
            self.counters["param_set_refused"] += 1
        else:
            self.params[name] = value
        self._param_value(link_index, name, sorted(self.params).index(name))

    def _decode_param(self, name: str, param_type: int, wire_value: float) -> float | None:
        """The value a PARAM_SET carries for ``name``, or None (counted) when it cannot be taken."""
        is_int = name in self.int_params
        if self.param_encoding is ParamEncoding.BYTEWISE:
            # The bytes are the value, so the type must be the parameter's own (PX4 stores the bytes).
            expected = mav.MAV_PARAM_TYPE_INT32 if is_int else mav.MAV_PARAM_TYPE_REAL32
            if param_type != expected:
                self.counters["param_set_type_mismatch"] += 1
                return None
            if is_int:
                return float(float_bytes_as_int(wire_value))
        if not math.isfinite(wire_value):
            return None
        return float(round(wire_value)) if is_int else float(wire_value)

    def _param_value(self, link_index: int, name: str, index: int) -> None:
        is_int = name in self.int_params
        kind = mav.MAV_PARAM_TYPE_INT32 if is_int else mav.MAV_PARAM_TYPE_REAL32
        value = self.params[name]
        if is_int and self.param_encoding is ParamEncoding.BYTEWISE:
            wire = int_as_float_bytes(int(value))
        else:
            wire = float(value)
        codec = self.links[link_index].codec
        self._send(link_index, codec.param_value_encode(name.encode(), wire, kind, len(self.params), index))

    # -- small protocols ------------------------------------------------------------------------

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

    # -- the services a simulator does not have: answered, not left to time out -----------------

    def _on_mission_request_list(self, link_index: int, message: Any, now: float) -> None:
        """The mission store is empty, for every mission type."""
        if message.target_system in (0, self.sysid):
            codec = self.links[link_index].codec
            src = (message.get_srcSystem(), message.get_srcComponent())
            self._send(link_index, codec.mission_count_encode(*src, 0, message.mission_type))

    def _on_mission_count(self, link_index: int, message: Any, now: float) -> None:
        """An upload: nothing is stored, so any item is too many (MAV_MISSION_NO_SPACE); none is fine."""
        if self._addressed_to_me(message.target_system, message.target_component):
            result = mav.MAV_MISSION_ACCEPTED if message.count == 0 else mav.MAV_MISSION_NO_SPACE
            self._mission_ack(link_index, message, result)
            self.counters["mission_uploads_refused" if message.count else "mission_uploads_empty"] += 1

    def _on_mission_clear_all(self, link_index: int, message: Any, now: float) -> None:
        if self._addressed_to_me(message.target_system, message.target_component):
            self._mission_ack(link_index, message, mav.MAV_MISSION_ACCEPTED)

    def _mission_ack(self, link_index: int, message: Any, result: int) -> None:
        codec = self.links[link_index].codec
        src = (message.get_srcSystem(), message.get_srcComponent())
        self._send(link_index, codec.mission_ack_encode(*src, result, message.mission_type))

    def _on_file_transfer_protocol(self, link_index: int, message: Any, now: float) -> None:
        """MAVLink FTP is not served: every request gets a NAK with UnknownCommand at once, so a
        client that tries it anyway (MAVProxy's parameter download) falls back instead of waiting."""
        if message.target_system not in (0, self.sysid) or message.target_component not in (0, 1):
            return
        request = bytes(message.payload)
        seq = int.from_bytes(request[0:2], "little")
        reply = bytearray(251)
        reply[0:2] = ((seq + 1) % 65536).to_bytes(2, "little")
        reply[2] = request[2]  # session
        reply[3] = FTP_NAK
        reply[4] = 1  # size: one error byte
        reply[5] = request[3]  # the opcode refused
        reply[12] = FTP_ERROR_UNKNOWN_COMMAND
        codec = self.links[link_index].codec
        self._send(
            link_index,
            codec.file_transfer_protocol_encode(0, message.get_srcSystem(), message.get_srcComponent(), list(reply)),
        )
        self.counters["ftp_refused"] += 1

    # -- output ---------------------------------------------------------------------------------

    def _boot_ms(self, now: float) -> int:
        return int((now - self.boot_s) * 1000) & 0xFFFFFFFF

    def _boot_us(self, now: float) -> int:
        return int((now - self.boot_s) * 1e6)

    def _boot_ns(self, now: float) -> int:
        return max(1, int((now - self.boot_s) * 1e9))

    def get_timer(self) -> float:
        """When ``handle_timer`` must next run."""
        due = [self._next_heartbeat_s]
        due += [t for link in self.links for t in link.next_due_s.values()]
        return min(due)

    def handle_timer(self, now: float) -> None:
        """Send the heartbeat (1 Hz) and every stream that is due."""
        if now >= self._next_heartbeat_s:
            self._next_heartbeat_s += (
                1.0 if now - self._next_heartbeat_s < 1.0 else math.ceil(now - self._next_heartbeat_s)
            )
            self._broadcast(self.heartbeat)
        for index, link in enumerate(self.links):
            for msg_id, interval in link.intervals_s.items():
                due = link.next_due_s.setdefault(msg_id, now)
                if now >= due:
                    link.next_due_s[msg_id] = due + interval if now - due < interval else now + interval
                    self._send_message(index, msg_id, now)

    def _set_interval(self, link_index: int, msg_id: float, interval_us: float, now: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL: -1 stops a stream, 0 restores its default, else the interval."""
        link = self.links[link_index]
        if not math.isfinite(msg_id) or not math.isfinite(interval_us):
            return int(mav.MAV_RESULT_FAILED)
        msg = int(msg_id)
        if msg not in self._encoders:
            return int(mav.MAV_RESULT_FAILED)
        if interval_us < 0:
            link.intervals_s.pop(msg, None)
            link.next_due_s.pop(msg, None)
        else:
            defaults = self.onboard_streams_hz if link.onboard else self.normal_streams_hz
            hz = defaults.get(msg, 1.0) if interval_us == 0 else 1e6 / max(interval_us, 1000.0)
            link.intervals_s[msg] = 1.0 / hz
            link.next_due_s[msg] = now
        return int(mav.MAV_RESULT_ACCEPTED)

    def _send_message(self, link_index: int, msg_id: int, now: float) -> bool:
        """Send one message now; False when there is no such message or nothing to say."""
        encoder = self._encoders.get(msg_id)
        if encoder is None:
            return False
        message = encoder(self.links[link_index].codec, now)
        if message is None:
            return False
        self._send(link_index, message)
        return True
