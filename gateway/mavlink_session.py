"""The gateway's MAVLink session with one PX4 vehicle: sans-IO, pymavlink only as the codec.

Feed ``receive_datagram(data, now)``, send ``datagrams_to_send()``, wake at ``get_timer()`` and
call ``handle_timer(now)``, and drain ``next_event()``. Nothing here reads a clock or a socket.

Theory of operation.
  * Identity: sysid/compid of an onboard computer (default 200/191, ``[mavlink] system_id`` /
    ``component_id``), never the vehicle's nor QGC's 255; HEARTBEAT at 1 Hz of type GCS by default
    (PX4 counts those for its data-link check) or ONBOARD_CONTROLLER (``[mavlink] mav_type``).
  * The vehicle: the first HEARTBEAT from ``target_sysid`` compid 1 with autopilot PX4 connects
    (``VehicleConnected``); VEHICLE_TIMEOUT_S without any frame taken from it loses it
    (``VehicleLost``): any frame, as MAVSDK does, so a lossy link that drops the 1 Hz heartbeats
    while ~50 other telemetry messages a second still arrive does not lose a healthy vehicle.
  * Decoding: only the messages the session acts on (HANDLED_MESSAGES) are decoded: the two
    high-rate streams (ATTITUDE_QUATERNION, EXTENDED_SYS_STATE) frame by frame from pymavlink's
    own layouts and CRC seeds (mhg_common.mavlink_fixed, a tenth of pymavlink's parser's cost),
    the rest through pymavlink's parser; a frame failing its CRC is counted (``bad_frames``).
    The vehicle's other frames prove it alive (after the signature check, when signing is on)
    and are counted (``not_decoded``), but are never unpacked. Their CRC is not checked either:
    on UDP a corrupt datagram is dropped by the kernel's checksum, and an undecoded frame can
    change nothing but liveness.
  * Autopilot profile (gateway.autopilots, ``[mavlink] autopilot``): which HEARTBEAT.autopilot
    connects, how custom_mode reads as a mode, the streams to ask for on connect (ArduCopter
    streams nothing unasked) and the parameters that must hold a value before the vehicle is
    ``prepared`` (ArduCopter's GUID_OPTIONS thrust bit, ATC_ANGLE_BOOST off): each is read, set if
    it differs, and confirmed from its PARAM_VALUE echo (``VehicleReady``), again after a reboot.
  * Telemetry trim (``trim_telemetry``, on by default): each stream the vehicle's autopilot sends
    that the session does not use is switched off with SET_MESSAGE_INTERVAL (511, interval -1),
    one command at a time (a 511's ACK does not say which message it was for), once per vehicle
    boot: PX4's onboard link sends ~340 frames/s of which the gateway reads ~31, which at a fleet
    is most of the gateway's and the vehicle's MAVLink work. A used stream sent faster than the
    gateway needs (ATTITUDE_QUATERNION at PX4's onboard 50 Hz) is measured over its first second
    and asked down to ``ATTITUDE_STREAM_HZ`` (25), once per boot; a slower one is never raised.
    Trims wait while the vehicle is armed on a paced uplink: flight does not need them, and each
    would ride in a setpoint's datagram and be lost with it. Off when the link is
    shared with other consumers (a MAVLink router), since stream rates are per link.
  * Commands: COMMAND_LONG with NaN in unused params; the ACK must come from the target and echo
    the command. Without one within 0.5 s the command is sent again, 3 retries (MAVSDK's timing);
    IN_PROGRESS extends the wait to 3 s. ``CommandAcked`` / ``CommandFailed`` report the outcome.
  * Modes are confirmed from HEARTBEAT.custom_mode, not from the ACK (some PX4 versions ACK
    twice): ``ModeConfirmed`` when the requested mode is reported, ``ModeChanged`` whenever the
    reported mode changes.
  * Link latency: a TIMESYNC request (tc1 = 0) every TIMESYNC_PROBE_PERIOD_S until RTT_WINDOW
    round trips are measured, then every TIMESYNC_PERIOD_S; the vehicle's reply echoes ts1, and
    the round trip from the moment the request left to the reply's arrival gives
    ``one_way_latency_s`` (half the median of the last RTT_WINDOW round trips), which the
    gateway's look-ahead uses when ``link_latency_s = "auto"``. PX4 answers on every link.
  * Setpoints: SET_ATTITUDE_TARGET with the attitude ignored (type_mask 128), body rates in rad/s
    FRD and normalised thrust, sent when the caller says so (streaming is the caller's rhythm).
  * Loss (``lossy``): a gap in the sequence numbers of the autopilot's frames, or a TIMESYNC
    request unanswered for TIMESYNC_LOST_AFTER_S, marks the link lossy for LOSS_MEMORY_S; the
    core repeats setpoints only then (gateway/core.py).
  * External vision (``send_vision``): the mocap's pose as ODOMETRY for the autopilot's estimator
    (what MAVROS's vision topics become on PX4), latest-wins and below every other frame; while
    setpoints stream it rides in the datagram of the next setpoint (paced or not: a radio the
    gateway was not told about spends a slot per datagram too), and only while none stream (on
    the ground) does it go alone.
  * Pacing (``uplink_rate_hz``, a radio whose budget is datagrams a second, as the paper's 16 Hz):
    one datagram per slot. A setpoint leaves at once and carries every frame queued since it
    (commands, heartbeats, TIMESYNC, vision), so no frame takes a setpoint's slot; without
    setpoints (on the ground) the queued frames share a free slot.
  * Signing (optional, a 32-byte key): every frame out is signed, stamped from the injected wall
    clock (never below the last stamp + 1); a frame in changes state only if it comes from the
    target system with a valid signature and a fresh timestamp (mhg_common.mavlink_signing checks
    the signature before any replay state changes, so a forged frame changes nothing). HEARTBEAT
    is no exception: mode and armed come only from signed heartbeats. Unsigned frames are taken
    only for the ids in ``unsigned_allowed`` (default RADIO_STATUS). Every refusal is counted by
    reason (``signing_rejected:<reason>``).
  * Restarts: a ``time_boot_ms`` from the vehicle's autopilot (component 1) more than
    RESTART_BACKSTEP_MS below the highest seen means it booted again (``VehicleRestarted``),
    noticed with its first attitude message, well before any silence timeout: a restarted
    vehicle is disarmed on the ground.
  * The autopilot's own hover: ATTITUDE_TARGET (which PX4 stamps with its attitude setpoint's time,
    so it is no clock) gives ``hover_thrust_norm``, the thrust the vehicle's own position loop
    holds it with, while it is fresh; a take-over engages from it (gateway/core.py).
  * Hostile traffic is cheap: a datagram is first split into frames by their headers alone
    (mhg_common.mavlink_frames); one that is not whole MAVLink frames is refused unparsed
    (``bad_datagrams``), other systems' frames are counted and never decoded (``other_systems``).
  * ``receive_datagram`` says whether the datagram carried a frame it took from the target system
    (signed, when signing is on): only such a datagram may teach the caller the vehicle's address.
  * What it never does: raise on bad bytes (counted), act on frames from other systems.
"""

from __future__ import annotations

import math
import struct
from collections import Counter, deque
from collections.abc import Callable, Collection
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mav

from gateway.autopilots import ATTITUDE_STREAM_HZ, PX4, AutopilotProfile, RequiredParam
from mhg_common.mavlink_fixed import decode_fixed, encode_fixed, fixed_layout
from mhg_common.mavlink_frames import FrameHeader, split_frames
from mhg_common.mavlink_signing import Rejection, SigningState
from mhg_geometry.rotations import FloatArray

HANDLED_MESSAGES = frozenset(
    {
        mav.MAVLINK_MSG_ID_HEARTBEAT,
        mav.MAVLINK_MSG_ID_TIMESYNC,
        mav.MAVLINK_MSG_ID_COMMAND_ACK,
        mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
        mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
        mav.MAVLINK_MSG_ID_STATUSTEXT,
        mav.MAVLINK_MSG_ID_PARAM_VALUE,
        mav.MAVLINK_MSG_ID_ATTITUDE_TARGET,
    }
)
"""The messages the session has a handler for (``_on_<name>``; a test keeps the two equal)."""
STAMPED_AT_THEIR_EVENT = frozenset({"ATTITUDE_TARGET"})
"""Messages whose time_boot_ms is when their content was made, not now (PX4 stamps ATTITUDE_TARGET
with its attitude setpoint's time): they say nothing about a restart."""
HOVER_SETPOINT_MAX_AGE_MS = 1000
"""How old, on the vehicle's clock, the autopilot's last attitude setpoint may be for its thrust to
count as what the vehicle holds now: two periods of the 2 Hz stream asked for (gateway.autopilots).
In rate OFFBOARD the stamp stands still, so it soon is older."""
_FIXED = {
    c.id: fixed_layout(c) for c in (mav.MAVLink_attitude_quaternion_message, mav.MAVLink_extended_sys_state_message)
}
"""The handled streams decoded without pymavlink's parser (mhg_common.mavlink_fixed): 30 of the
31 frames a second of a trimmed onboard link."""
STREAM_CAP_MARGIN = 1.2
"""ATTITUDE_QUATERNION is asked down to ATTITUDE_STREAM_HZ only when measured above this many
times it: a stream at the rate already, give or take a lost frame, is left alone."""
NOT_STREAMS = frozenset({mav.MAVLINK_MSG_ID_COMMAND_LONG, mav.MAVLINK_MSG_ID_COMMAND_INT})
"""Unused messages that are not streams (the vehicle's own commands): never trimmed."""
HEARTBEAT_PERIOD_S = 1.0
TIMESYNC_PERIOD_S = 2.0
"""Every 2 s: one frame in 32 of the paper's 16 Hz radio, enough to follow a link's latency."""
TIMESYNC_PROBE_PERIOD_S = 0.25
"""Until RTT_WINDOW round trips are in. Before the first, the look-ahead flies the fallback latency;
at 40% loss both ways only a round trip in three comes back, and with a 2 s cadence the fault
matrix's loss_40_50ms flew 2 of 10 figure-8s (and one CI run) on too short a latency for
seconds, oscillating to 15-23 cm RMS (22-34 cm with link_latency_s = 0.02 throughout; 9-21 mm
over 14 runs with these probes). The probes ride in setpoint datagrams, so a paced radio pays no slot for them."""
RTT_WINDOW = 5
VEHICLE_TIMEOUT_S = 1.5
"""Silence after which the vehicle is lost. Above PX4's COM_OF_LOSS_T (1 s) so that, when the
uplink died with the downlink, the vehicle's failsafe already flies it when the gateway lets go;
and well below the 3 s blackout of the fault matrix, so a stream resumed by a returning link cannot
pull a vehicle out of its failsafe back into OFFBOARD before the gateway has seen it leave
(PX4 returns to OFFBOARD when setpoints resume). A trimmed onboard link still sends about 31
frames a second (ATTITUDE_QUATERNION 25, EXTENDED_SYS_STATE 5, HEARTBEAT 1), so 1.5 s of silence
at 60% i.i.d. loss has odds of about 0.6⁴⁶ ≈ 10⁻¹⁰; PX4's normal-link streams (~36 frames/s),
0.6⁵⁴ ≈ 10⁻¹²."""
LOSS_MEMORY_S = 30.0
"""How long the link counts as lossy (``lossy``) after it was last seen losing a frame: a gap in
the sequence numbers of the autopilot's frames, or a TIMESYNC request unanswered after
TIMESYNC_LOST_AFTER_S (either direction's loss: the uplink's alone shows only there, one request
every 2 s, so a link losing a fifth of its uplink is seen within 10 s on average). Long, since a
link that lost once will again: at 20% uplink loss the odds of 30 s without a request lost are
0.8^15, 3.5%."""
TIMESYNC_LOST_AFTER_S = 1.0
"""A TIMESYNC request unanswered this long was lost, or its reply was (a 100 ms link with 30 ms
of jitter answers within about a quarter of it)."""
VISION_ALONE_AFTER_S = 0.1
"""On an unpaced uplink, how long vision waits for a setpoint's datagram before it goes alone: a
radio whose rate the gateway was not told (a link turned to 16 Hz mid-flight) spends a slot on
every datagram, and vision in its own datagrams would take the setpoints' slots."""
COMMAND_TIMEOUT_S = 0.5
COMMAND_RETRIES = 3
IN_PROGRESS_TIMEOUT_S = 3.0
PARAM_RETRY_S = 1.0
"""How long a required parameter's read or write waits for its PARAM_VALUE before it is asked again."""
RESTART_BACKSTEP_MS = 1000
"""A boot clock this far behind its highest value is a reboot: reordering never reaches 1 s."""
BOOT_MS_WRAP_GUARD = 1 << 31
"""A backstep beyond half of uint32 is time_boot_ms wrapping after 49.7 days, not a reboot."""
FORCE_MAGIC = 21196
OFFBOARD = (6, 0)
HOLD = (4, 3)
DEFAULT_UNSIGNED_ALLOWED = frozenset({mav.MAVLINK_MSG_ID_RADIO_STATUS})
"""Taken unsigned while signing is on: a radio modem's own reports cannot be signed."""


@dataclass(frozen=True, slots=True)
class VehicleConnected:
    """The first autopilot heartbeat arrived."""

    sysid: int


@dataclass(frozen=True, slots=True)
class VehicleReady:
    """The autopilot's required parameters are confirmed (gateway.autopilots): it may be flown."""

    autopilot: str


@dataclass(frozen=True, slots=True)
class VehicleLost:
    """No frame from the vehicle for VEHICLE_TIMEOUT_S."""

    silent_s: float


@dataclass(frozen=True, slots=True)
class VehicleRestarted:
    """The vehicle's boot clock went back: its autopilot restarted (it is on the ground, disarmed)."""

    previous_boot_ms: int
    boot_ms: int


@dataclass(frozen=True, slots=True)
class ModeChanged:
    """HEARTBEAT reports another (main, sub) mode."""

    main: int
    sub: int


@dataclass(frozen=True, slots=True)
class ModeConfirmed:
    """The mode the gateway asked for is reported in a HEARTBEAT."""

    main: int
    sub: int


@dataclass(frozen=True, slots=True)
class ArmedChanged:
    """HEARTBEAT's armed flag changed."""

    armed: bool


@dataclass(frozen=True, slots=True)
class CommandAcked:
    """A COMMAND_ACK for one of our commands (result as MAV_RESULT)."""

    command: int
    result: int


@dataclass(frozen=True, slots=True)
class CommandFailed:
    """No ACK after every retry."""

    command: int
    attempts: int


@dataclass(frozen=True, slots=True)
class StatusText:
    """A STATUSTEXT from the vehicle (PX4 explains refusals this way)."""

    severity: int
    text: str


Event = (
    VehicleConnected
    | VehicleReady
    | VehicleLost
    | VehicleRestarted
    | ModeChanged
    | ModeConfirmed
    | ArmedChanged
    | CommandAcked
    | CommandFailed
    | StatusText
)


@dataclass(slots=True)
class _Pending:
    command: int
    params: tuple[float, ...]
    deadline_s: float
    attempts: int


_COMMAND, _HEARTBEAT, _SETPOINT = 0, 1, 2
"""Uplink priorities when the session paces its frames (lowest first); external vision is below
them all and kept apart (``send_vision``): the newest one only, never queued behind another."""
RIDER_WAIT_PERIODS = 4
"""On a paced uplink, how many periods other frames wait for a setpoint whose slot is free (one a full
period after the last datagram) before they take a slot of their own, the setpoints queued then
dropped: setpoints sent faster than the radio's rate never leave a slot free."""
VISION_FRAMES = {"local_frd": mav.MAV_FRAME_LOCAL_FRD, "local_ned": mav.MAV_FRAME_LOCAL_NED}
"""ODOMETRY pose frames for the mocap's pose: FRD (a world frame of arbitrary heading: a mocap's
axes, unless aligned to north) or NED. PX4 takes both (mavlink_receiver.cpp; px4-conformance.md 5.2)."""
_NAN_COVARIANCE = [math.nan] + [0.0] * 20
"""Covariance unknown (NaN first): PX4 then uses its EKF2_EVP_NOISE / EKF2_EVA_NOISE parameters."""


class _Sink:
    def write(self, data: bytes) -> None:
        del data


GATEWAY_SYSID = 200
"""The gateway's default MAVLink identity: system 200, component 191 (MAV_COMP_ID_ONBOARD_COMPUTER),
HEARTBEAT type GCS ([mavlink] system_id, component_id, mav_type change it)."""
GATEWAY_COMPID = 191
GATEWAY_TYPE = mav.MAV_TYPE_GCS


class MavlinkSession:
    """One vehicle's session (see the module docstring)."""

    def __init__(
        self,
        target_sysid: int,
        now: float,
        own_sysid: int = GATEWAY_SYSID,
        own_compid: int = GATEWAY_COMPID,
        own_type: int = GATEWAY_TYPE,
        signing_key: bytes | None = None,
        wall_clock_10us: Callable[[], int] | None = None,
        uplink_rate_hz: float = 0.0,
        unsigned_allowed: Collection[int] = DEFAULT_UNSIGNED_ALLOWED,
        trim_telemetry: bool = True,
        autopilot: AutopilotProfile = PX4,
    ) -> None:
        if (own_sysid, own_compid) == (target_sysid, 1) or own_sysid == 255:
            raise ValueError(f"the gateway cannot use sysid/compid {own_sysid}/{own_compid}")
        self.target_sysid = target_sysid
        self._own_type = own_type
        self._codec = mav.MAVLink(_Sink(), srcSystem=own_sysid, srcComponent=own_compid)
        self._codec.robust_parsing = True
        # pymavlink verifies signatures only when its codec holds the key, and then unsafely (see
        # mhg_common.mavlink_signing): the decoder never holds it, the encoder only signs.
        self._decoder = mav.MAVLink(_Sink(), srcSystem=own_sysid, srcComponent=own_compid)
        self._decoder.robust_parsing = True
        self._signing: SigningState | None = None
        self._wall_clock_10us = wall_clock_10us
        self._unsigned_allowed = frozenset(unsigned_allowed)
        if signing_key is not None:
            if wall_clock_10us is None:
                raise ValueError("signing needs a wall clock (10 us since 2015) to stamp frames")
            self._signing = SigningState(signing_key, wall_clock_10us())
            self._codec.signing.secret_key, self._codec.signing.sign_outgoing = signing_key, True
        self._boot_s = now
        if not (math.isfinite(uplink_rate_hz) and uplink_rate_hz >= 0):
            raise ValueError(f"uplink_rate_hz must be >= 0 (0: unlimited), got {uplink_rate_hz}")
        self._frame_period_s = 1.0 / uplink_rate_hz if uplink_rate_hz > 0 else 0.0
        self._next_frame_s = -math.inf
        self._queue: list[tuple[int, int, Any]] = []  # (priority, order, message), packed when sent
        self._order = 0
        self._events: deque[Event] = deque()
        self._pending: dict[int, _Pending] = {}
        self._next_heartbeat_s = now
        self._next_timesync_s = now
        self._timesync_sent: dict[int, float] = {}  # ts1 -> when the request left
        self._last_seq: int | None = None  # of the autopilot's (component 1) newest frame
        self.link_loss_s = -math.inf
        """When the link was last seen losing a frame (see LOSS_MEMORY_S)."""
        self._round_trips: deque[float] = deque(maxlen=RTT_WINDOW)
        self.counters: Counter[str] = Counter()
        self.connected = False
        self.last_heartbeat_s = -math.inf
        self.last_heard_s = -math.inf
        """When a frame was last taken from the vehicle (any message): what liveness is judged on."""
        self.mode: tuple[int, int] | None = None
        self.armed = False
        self.system_status = 0
        self.landed_state = 0
        self.q_wxyz: tuple[float, float, float, float] | None = None
        self.attitude_time_s = -math.inf
        self._attitude_setpoint: tuple[float, int] | None = None  # ATTITUDE_TARGET: (thrust, time_boot_ms)
        self._boot_ms_high = -1
        self._wanted_mode: tuple[int, int] | None = None
        self._vision: tuple[int, int, list[float], list[float]] | None = None  # the newest vision pose not yet sent
        self._last_setpoint_s = -math.inf  # when a setpoint last left (vision waits for the next one)
        self._riders_since_s: float | None = None  # since when other frames wait for a setpoint's datagram
        self._trim = trim_telemetry
        self._trim_seen: set[int] = set()  # unused streams noticed since the vehicle booted
        self._interval_queue: deque[tuple[int, float]] = deque()  # (message id, interval in us; -1: off)
        self._interval_in_flight: tuple[int, float] | None = None
        self._attitude_rate_from: tuple[float, int] | None = None  # (first frame's time, frames since)
        self._attitude_rate_judged = False  # ATTITUDE_QUATERNION's rate decided on since the boot
        self.autopilot = autopilot
        self._params_wanted: dict[str, RequiredParam] = {}
        self._next_param_s = math.inf
        self._now_hint = now
        self._boot_seen = False
        self.prepared = not autopilot.required_params
        """The autopilot's required parameters are confirmed (always, for a profile without any)."""

    # -- sans-IO surface ------------------------------------------------------------------------

    def receive_datagram(self, data: bytes, now: float) -> bool:
        """Parse one datagram from the vehicle's port; True if it carried a frame taken from the
        target system (signed and fresh, when signing is on)."""
        frames = split_frames(data)
        if frames is None:
            self.counters["bad_datagrams"] += 1
            return False
        ours = [f for f in frames if f.sysid == self.target_sysid]
        if len(ours) < len(frames):
            self.counters["other_systems"] += len(frames) - len(ours)
        self._note_sequence(ours, now)
        wanted = [f for f in ours if f.msgid in HANDLED_MESSAGES and f.msgid not in _FIXED]
        fixed = [f for f in ours if f.msgid in _FIXED]
        unused = [f for f in ours if f.msgid not in HANDLED_MESSAGES]
        taken = bool(unused) and self._take_undecoded(data, unused, now)
        for f in fixed:
            taken = self._take_fixed(data, f, now) or taken
        if not wanted:
            return taken
        try:
            messages = self._decoder.parse_buffer(b"".join(data[f.start : f.end] for f in wanted)) or []
        except mav.MAVError:
            self.counters["bad_frames"] += 1
            return taken
        for message in messages:
            if message.get_type() == "BAD_DATA":
                self.counters["bad_frames"] += 1
            elif message.get_srcSystem() != self.target_sysid:
                self.counters["other_systems"] += 1
            elif (rejection := self._signing_rejection(bytes(message.get_msgbuf()), message.get_msgId())) is not None:
                self.counters[f"signing_rejected:{rejection.value}"] += 1
            else:
                taken = True
                self._take(message, message.get_type(), message.get_srcComponent(), now)
        return taken

    def _note_sequence(self, frames: list[FrameHeader], now: float) -> None:
        """Frames missing from the autopilot's sequence (``downlink_frames_missed``): a step of
        2..127 misses step - 1; a step of 0 is a duplicate and one of 128 or more a late frame
        (reordered), neither a loss. Checked before any signature: a forged frame can only make
        the link look lossy, which costs a repeat per setpoint and nothing else."""
        for f in frames:
            if f.compid != 1:
                continue
            if self._last_seq is not None:
                step = (f.seq - self._last_seq) % 256
                if step == 0 or step >= 128:
                    continue
                if step > 1:
                    self.counters["downlink_frames_missed"] += step - 1
                    self.link_loss_s = now
            self._last_seq = f.seq

    def lossy(self, now: float) -> bool:
        """Whether the link lost a frame in the last LOSS_MEMORY_S."""
        return now - self.link_loss_s < LOSS_MEMORY_S

    def _take_fixed(self, data: bytes, f: FrameHeader, now: float) -> bool:
        """A frame of the target's fast-decoded messages (``_FIXED``); True if it was taken."""
        message = decode_fixed(data, f, _FIXED[f.msgid])
        if message is None:
            self.counters["bad_frames"] += 1
            return False
        if (rejection := self._signing_rejection(data[f.start : f.end], f.msgid)) is not None:
            self.counters[f"signing_rejected:{rejection.value}"] += 1
            return False
        self._take(message, _FIXED[f.msgid].name, f.compid, now)
        return True

    def _take(self, message: Any, name: str, compid: int, now: float) -> None:
        """A message taken from the target system: liveness, its boot clock, its handler."""
        self.last_heard_s = now
        self._now_hint = now
        boot_ms = getattr(message, "time_boot_ms", None)  # the autopilot's clock, not a camera's
        if boot_ms is not None and compid == 1 and name not in STAMPED_AT_THEIR_EVENT:
            self._note_boot_ms(int(boot_ms))
        handler = getattr(self, f"_on_{name.lower()}", None)
        if handler is not None:
            handler(message, now)

    def _take_undecoded(self, data: bytes, frames: list[FrameHeader], now: float) -> bool:
        """The target's frames the session has no use for: liveness (once signed, with signing
        on) and the telemetry trim, without decoding them. True if any was taken."""
        taken = False
        for f in frames:
            if (rejection := self._signing_rejection(data[f.start : f.end], f.msgid)) is not None:
                self.counters[f"signing_rejected:{rejection.value}"] += 1
                continue
            taken = True
            self.counters["not_decoded"] += 1
            if f.compid == 1 and f.msgid not in NOT_STREAMS:
                self._note_unused_stream(f.msgid, now)
        if taken:
            self.last_heard_s = now
        return taken

    def _note_unused_stream(self, msgid: int, now: float) -> None:
        if self._trim and msgid not in self._trim_seen:
            self._trim_seen.add(msgid)
            self._interval_queue.append((msgid, -1.0))
            self._advance_trim(now)

    def _advance_trim(self, now: float) -> None:
        """Send the next SET_MESSAGE_INTERVAL (a trim, -1, or a stream the profile asks for) if none
        is in flight (see the module docstring)."""
        if (
            not self._interval_queue
            or not self.connected
            or mav.MAV_CMD_SET_MESSAGE_INTERVAL in self._pending
            or (self.armed and self._frame_period_s > 0)
        ):
            return
        self._interval_in_flight = self._interval_queue.popleft()
        msgid, interval_us = self._interval_in_flight
        self.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, (float(msgid), interval_us), now)

    def _vehicle_booted(self, now: float) -> None:
        """A vehicle first heard, or heard again after a reboot: ask for the streams the profile
        needs and check its required parameters (its defaults are back)."""
        for msgid, hz in self.autopilot.requested_streams_hz:
            self._interval_queue.append((msgid, 1e6 / hz))
        if self.autopilot.required_params:
            self.prepared = False
            self._params_wanted = {p.name: p for p in self.autopilot.required_params}
            self._request_params(now)

    def _request_params(self, now: float) -> None:
        for name in self._params_wanted:
            self._send(self._codec.param_request_read_encode(self.target_sysid, 1, name.encode(), -1), _COMMAND)
            self.counters["param_reads_sent"] += 1
        self._next_param_s = now + PARAM_RETRY_S if self._params_wanted else math.inf

    def _note_boot_ms(self, boot_ms: int) -> None:
        backstep = self._boot_ms_high - boot_ms
        if RESTART_BACKSTEP_MS < backstep < BOOT_MS_WRAP_GUARD:
            self._events.append(VehicleRestarted(self._boot_ms_high, boot_ms))
            self.counters["vehicle_restarts"] += 1
            self._trim_seen.clear()  # a rebooted autopilot streams its defaults again
            self._attitude_rate_from, self._attitude_rate_judged = None, False
            self._attitude_setpoint = None  # stamped on the old boot's clock
            self._vehicle_booted(self._now_hint)
            self._boot_ms_high = boot_ms
        elif boot_ms > self._boot_ms_high or backstep >= BOOT_MS_WRAP_GUARD:
            self._boot_ms_high = boot_ms

    def _signing_rejection(self, frame: bytes, msgid: int) -> Rejection | None:
        """Why signing refuses this frame (None with signing off, or an allowed unsigned id)."""
        if self._signing is None:
            return None
        rejection = self._signing.check(frame)
        if rejection is Rejection.UNSIGNED and msgid in self._unsigned_allowed:
            return None
        return rejection

    @property
    def one_way_latency_s(self) -> float | None:
        """Half the median TIMESYNC round trip of the last RTT_WINDOW, or None before the first."""
        if not self._round_trips:
            return None
        ordered = sorted(self._round_trips)
        return 0.5 * ordered[len(ordered) // 2]

    @property
    def boot_s(self) -> float:
        """The session's start on the caller's clock: SET_ATTITUDE_TARGET's time_boot_ms counts from it."""
        return self._boot_s

    def datagrams_to_send(self, now: float | None = None) -> list[bytes]:
        """Frames to send to the vehicle, oldest first, packed (sequence, signature) as they leave.

        With an uplink rate (a radio that carries the first datagram of each slot and drops the
        rest), everything leaves in one datagram per slot: a setpoint at once, carrying every frame
        queued since (commands, heartbeats, TIMESYNC; counted as ``frames_with_setpoint``) and the
        newest vision pose; while setpoints stream, other frames wait for the next setpoint (at most
        a period), and only when none has left for two periods do they go, together, in a free
        slot. ``now`` is required then."""
        if not self._queue and self._vision is None:
            return []
        if self._frame_period_s == 0.0:
            chosen, self._queue = self._queue, []
            out = [self._pack(message, now) for _, _, message in chosen]
            setpoints = [i for i, entry in enumerate(chosen) if entry[0] == _SETPOINT]
            if setpoints and now is not None:
                self._last_setpoint_s = now
            if self._vision is not None:
                if setpoints:  # in the last setpoint's datagram, as on a paced uplink
                    vision, self._vision = self._vision, None
                    out[setpoints[-1]] += self._pack(self._vision_message(vision), now)
                    self.counters["vision_with_setpoint"] += 1
                elif now is None or now - self._last_setpoint_s >= VISION_ALONE_AFTER_S:
                    vision, self._vision = self._vision, None
                    out.append(self._pack(self._vision_message(vision), now))
                # else: setpoints stream; it rides with the next one (get_timer wakes for it otherwise)
            return out
        if now is None:
            raise ValueError("a rate-limited session needs now to pace its frames")
        waiting = [entry for entry in self._queue if entry[0] == _SETPOINT]
        riders = sorted(entry for entry in self._queue if entry[0] != _SETPOINT)
        free = now >= self._next_frame_s  # a full period since the last datagram: first in its slot
        if riders and self._riders_since_s is None:
            self._riders_since_s = now
        waited = 0.0 if self._riders_since_s is None else now - self._riders_since_s
        starving = bool(riders) and waited >= RIDER_WAIT_PERIODS * self._frame_period_s
        sent_setpoint = bool(waiting) and not starving
        if sent_setpoint:
            carried = riders if free else []  # in a shared slot the radio would drop them with the setpoint
            data = b"".join(self._pack(message, now) for _, _, message in carried)
            if len(waiting) > 1:
                self.counters["setpoints_displaced"] += len(waiting) - 1  # a newer one took their slot
            data += self._pack(waiting[-1][2], now)
            if carried:
                self.counters["frames_with_setpoint"] += len(carried)
            self._queue = [] if carried else riders
            self._last_setpoint_s = now
        else:
            if waiting:  # the others waited too long for a setpoint in a free slot: they take the slot
                for entry in waiting:
                    self._queue.remove(entry)
                self.counters["setpoints_displaced"] += len(waiting)
            elif not starving and now - self._last_setpoint_s < 2 * self._frame_period_s:
                return []  # setpoints may still stream: wait for the next one's datagram
            if not free:
                return []
            carried = riders
            data = b"".join(self._pack(message, now) for _, _, message in carried)
            self._queue = []
        if carried:
            self._riders_since_s = None
        self._next_frame_s = now + self._frame_period_s
        if self._vision is not None and (sent_setpoint or carried or not riders):
            vision, self._vision = self._vision, None
            data += self._pack(self._vision_message(vision), now)
            if sent_setpoint:
                self.counters["vision_with_setpoint"] += 1
        return [data]

    def has_output(self) -> bool:
        """Whether a frame waits to be sent (``datagrams_to_send`` would pack something, or on a
        paced uplink holds it for its slot)."""
        return bool(self._queue) or self._vision is not None

    def next_event(self) -> Event | None:
        """The oldest unread event, or None."""
        return self._events.popleft() if self._events else None

    def get_timer(self) -> float:
        """When ``handle_timer`` must next run."""
        due = [self._next_heartbeat_s, self._next_timesync_s, self._next_param_s]
        due += [p.deadline_s for p in self._pending.values()]
        if self._frame_period_s > 0 and any(entry[0] == _SETPOINT for entry in self._queue):
            due.append(self._next_frame_s)
        elif self._frame_period_s > 0 and (self._queue or self._vision is not None):
            wait = self._last_setpoint_s + 2 * self._frame_period_s  # for the setpoints' stream to stop
            if self._queue and self._riders_since_s is not None:
                wait = min(wait, self._riders_since_s + RIDER_WAIT_PERIODS * self._frame_period_s)
            due.append(max(self._next_frame_s, wait))
        elif self._vision is not None:
            due.append(self._last_setpoint_s + VISION_ALONE_AFTER_S)
        if self.connected:
            due.append(self.last_heard_s + VEHICLE_TIMEOUT_S)
        return min(due)

    def handle_timer(self, now: float) -> None:
        """Heartbeat, command retries and vehicle-silence detection."""
        if now >= self._next_heartbeat_s:
            self._send(
                self._codec.heartbeat_encode(self._own_type, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE),
                _HEARTBEAT,
            )
            self._next_heartbeat_s = max(self._next_heartbeat_s + HEARTBEAT_PERIOD_S, now)
        if now >= self._next_timesync_s:
            ts1 = max(1, int((now - self._boot_s) * 1e9))
            self._send(self._codec.timesync_encode(0, ts1), _HEARTBEAT)
            period = TIMESYNC_PERIOD_S if len(self._round_trips) == RTT_WINDOW else TIMESYNC_PROBE_PERIOD_S
            self._next_timesync_s = now + period
            for ts1_sent, sent_s in list(self._timesync_sent.items()):
                if now - sent_s > TIMESYNC_LOST_AFTER_S:  # never answered: lost either way
                    del self._timesync_sent[ts1_sent]
                    self.counters["timesync_unanswered"] += 1
                    self.link_loss_s = now
            while len(self._timesync_sent) > RTT_WINDOW:
                del self._timesync_sent[min(self._timesync_sent)]
        for command, pending in list(self._pending.items()):
            if now < pending.deadline_s:
                continue
            if pending.attempts > COMMAND_RETRIES:
                del self._pending[command]
                self._events.append(CommandFailed(command, pending.attempts))
                self.counters["commands_failed"] += 1
                if command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
                    self.counters["stream_trim_unanswered"] += 1
                    self._advance_trim(now)
            else:
                self._transmit(pending, now)
        if now >= self._next_param_s:
            self._request_params(now)  # a read or write of a required parameter went unanswered
        if self.connected and now - self.last_heard_s >= VEHICLE_TIMEOUT_S:
            self.connected = False
            self._events.append(VehicleLost(now - self.last_heard_s))

    # -- requests -------------------------------------------------------------------------------

    def drop_setpoints(self) -> int:
        """Forget the setpoints and the vision pose not yet sent (this gateway no longer owns the
        vehicle: nothing it decided as owner may leave after that); returns how many."""
        dropped = [e for e in self._queue if e[0] == _SETPOINT]
        for entry in dropped:
            self._queue.remove(entry)
        count = len(dropped) + (self._vision is not None)
        self._vision = None
        if count:
            self.counters["setpoints_dropped_not_owner"] += count
        return count

    def send_rates(self, rates_frd_rad_s: tuple[float, float, float], thrust_norm: float, now: float) -> None:
        """One SET_ATTITUDE_TARGET: body rates and normalised thrust, attitude ignored."""
        if not all(math.isfinite(v) for v in (*rates_frd_rad_s, thrust_norm)):
            raise ValueError(f"setpoint is not finite: rates {rates_frd_rad_s}, thrust {thrust_norm}")
        time_ms = int((now - self._boot_s) * 1000) & 0xFFFFFFFF
        thrust = min(1.0, max(0.0, thrust_norm))
        if self._signing is None:  # the fleet's most frequent frame: encoded without pymavlink's objects
            wire = (time_ms, 1.0, 0.0, 0.0, 0.0, *rates_frd_rad_s, thrust, self.target_sysid, 1, 128)
            message: Any = encode_fixed(mav.MAVLink_set_attitude_target_message, *wire)
        else:
            message = self._codec.set_attitude_target_encode(
                time_ms, self.target_sysid, 1, 128, [1.0, 0.0, 0.0, 0.0], *rates_frd_rad_s, thrust
            )
        self._send(message, _SETPOINT)
        self.counters["setpoints_sent"] += 1

    def send_vision(
        self, position_m: FloatArray, q_wxyz: FloatArray, capture_s: float, frame: int = mav.MAV_FRAME_LOCAL_FRD
    ) -> None:
        """External vision for the autopilot's estimator: one ODOMETRY with the mocap's pose (body
        FRD in ``frame``), stamped with its capture time on the session's clock (microseconds
        since ``boot_s``, the clock of SET_ATTITUDE_TARGET's time_boot_ms), estimator type VISION
        (EKF2 fuses 0-3, not MOCAP), velocity, rates and covariances unknown (NaN). Only the newest
        waits to be sent: a newer pose replaces one not yet sent (``vision_replaced``)."""
        if self._vision is not None:
            self.counters["vision_replaced"] += 1
        # Kept as numbers and encoded when it leaves: a pose replaced before then costs no encoding.
        self._vision = (max(0, int((capture_s - self._boot_s) * 1e6)), frame, position_m.tolist(), q_wxyz.tolist())
        self.counters["vision_queued"] += 1

    def vision_waits(self, now: float) -> bool:
        """Whether the vision pose queued now waits to ride in the next setpoint's datagram on an
        unpaced uplink (setpoints stream: one left under VISION_ALONE_AFTER_S ago). Then nothing
        leaves now, and the deadline it waits for is later than the next tick's (a fleet need not
        flush the vehicle for it). False on a paced uplink, whose slots decide."""
        return self._frame_period_s == 0.0 and now - self._last_setpoint_s < VISION_ALONE_AFTER_S

    def request_mode(self, main: int, sub: int, now: float) -> None:
        """DO_SET_MODE with the custom-mode flag; confirmation comes from HEARTBEAT."""
        self._wanted_mode = (main, sub)
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        self.command(mav.MAV_CMD_DO_SET_MODE, (float(base), float(main), float(sub)), now)

    def arm(self, now: float) -> None:
        """ARM_DISARM 1."""
        self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), now)

    def disarm(self, now: float, kill: bool = False) -> None:
        """ARM_DISARM 0; ``kill`` adds PX4's force value, which stops the motors even in the air."""
        self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, (0.0, float(FORCE_MAGIC) if kill else math.nan), now)

    def emergency_stop(self, now: float) -> None:
        """PX4's kill (ARM_DISARM 0 with the force value) and nothing else: every queued setpoint and
        every pending command is dropped first, so no frame but the kill (and heartbeats) follows."""
        self._queue = [e for e in self._queue if e[0] == _HEARTBEAT]
        self._pending.clear()
        self.disarm(now, kill=True)

    def command(self, command: int, params: tuple[float, ...], now: float) -> None:
        """Send a COMMAND_LONG (unused params NaN) and track it until ACKed or failed."""
        pending = _Pending(command, params + (math.nan,) * (7 - len(params)), now, 0)
        self._pending[command] = pending
        self._transmit(pending, now)

    def _transmit(self, pending: _Pending, now: float) -> None:
        self._send(
            self._codec.command_long_encode(self.target_sysid, 1, pending.command, pending.attempts, *pending.params),
            _COMMAND,
        )
        pending.attempts += 1
        pending.deadline_s = now + COMMAND_TIMEOUT_S
        self.counters["commands_sent"] += 1

    def _send(self, message: Any, priority: int) -> None:
        self._queue.append((priority, self._order, message))
        self._order += 1

    def _vision_message(self, vision: tuple[int, int, list[float], list[float]]) -> Any:
        """A waiting vision pose (see ``send_vision``) as ODOMETRY."""
        time_usec, frame, p, q = vision
        nan3 = (math.nan, math.nan, math.nan)
        if self._signing is None:
            return encode_fixed(
                mav.MAVLink_odometry_message, time_usec, *p, *q, *nan3, *nan3, *_NAN_COVARIANCE, *_NAN_COVARIANCE,
                frame, mav.MAV_FRAME_BODY_FRD, 0, mav.MAV_ESTIMATOR_TYPE_VISION, 0,
            )  # fmt: skip
        return self._codec.odometry_encode(
            time_usec, frame, mav.MAV_FRAME_BODY_FRD, *p, q, *nan3, *nan3, _NAN_COVARIANCE, _NAN_COVARIANCE,
            0, mav.MAV_ESTIMATOR_TYPE_VISION, 0,
        )  # fmt: skip

    def _pack(self, message: Any, now: float | None) -> bytes:
        if now is not None and message.get_msgId() == mav.MAVLINK_MSG_ID_TIMESYNC:
            self._timesync_sent[message.ts1] = now
        if self._signing is not None and self._wall_clock_10us is not None:
            self._codec.signing.timestamp = self._signing.next_outgoing(self._wall_clock_10us())
        data = bytes(message.pack(self._codec))
        self._codec.seq = (self._codec.seq + 1) % 256
        return data

    # -- message handlers -----------------------------------------------------------------------

    def _on_heartbeat(self, message: Any, now: float) -> None:
        if message.get_srcComponent() != 1 or message.autopilot != self.autopilot.mav_autopilot:
            return
        self.last_heartbeat_s = now
        if not self.connected:
            self.connected = True
            self._timesync_sent.clear()  # asked before anyone listened: no loss when unanswered
            self._events.append(VehicleConnected(message.get_srcSystem()))
            if not self._boot_seen:
                self._boot_seen = True
                self._vehicle_booted(now)
        if message.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            mode = self.autopilot.decode_mode(message.custom_mode)
            if mode != self.mode:
                self.mode = mode
                self._events.append(ModeChanged(*mode))
            if self._wanted_mode == mode:
                self._wanted_mode = None
                self._events.append(ModeConfirmed(*mode))
        armed = bool(message.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        if armed != self.armed:
            self.armed = armed
            self._events.append(ArmedChanged(armed))
        self.system_status = message.system_status
        self._advance_trim(now)

    def _on_timesync(self, message: Any, now: float) -> None:
        if message.tc1 == 0 and message.get_srcComponent() == 1:
            self._note_unused_stream(mav.MAVLINK_MSG_ID_TIMESYNC, now)  # PX4's own requests: a stream we do not use
        sent = self._timesync_sent.pop(message.ts1, None) if message.tc1 != 0 else None
        if sent is not None and now >= sent:
            self._round_trips.append(now - sent)
            self.counters["timesync_round_trips"] += 1

    def _on_command_ack(self, message: Any, now: float) -> None:
        pending = self._pending.get(message.command)
        if pending is None or message.get_srcComponent() != 1:
            self.counters["unexpected_acks"] += 1
            return
        if message.result == mav.MAV_RESULT_IN_PROGRESS:
            pending.deadline_s = now + IN_PROGRESS_TIMEOUT_S
            return
        del self._pending[message.command]
        self._events.append(CommandAcked(message.command, message.result))
        if message.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            accepted = message.result == mav.MAV_RESULT_ACCEPTED
            requested = self._interval_in_flight is not None and self._interval_in_flight[1] > 0
            if requested:
                self.counters["streams_requested" if accepted else "stream_request_refused"] += 1
            else:
                self.counters["streams_trimmed" if accepted else "stream_trim_refused"] += 1
            self._interval_in_flight = None
            self._advance_trim(now)

    def _on_extended_sys_state(self, message: Any, now: float) -> None:
        self.landed_state = message.landed_state

    def _on_attitude_quaternion(self, message: Any, now: float) -> None:
        self.q_wxyz = (message.q1, message.q2, message.q3, message.q4)
        self.attitude_time_s = now
        if self._trim and not self._attitude_rate_judged:
            self._judge_attitude_rate(now)

    def _judge_attitude_rate(self, now: float) -> None:
        """Over the stream's first second since the boot: faster than ATTITUDE_STREAM_HZ (by
        STREAM_CAP_MARGIN), ask for ATTITUDE_STREAM_HZ; either way, decided until the next boot."""
        if self._attitude_rate_from is None:
            self._attitude_rate_from = (now, 0)
            return
        since, frames = self._attitude_rate_from[0], self._attitude_rate_from[1] + 1
        self._attitude_rate_from = (since, frames)
        if now - since < 1.0:
            return
        self._attitude_rate_judged = True
        if frames / (now - since) > STREAM_CAP_MARGIN * ATTITUDE_STREAM_HZ:
            self.counters["stream_caps_asked"] += 1
            self._interval_queue.append((mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 1e6 / ATTITUDE_STREAM_HZ))
            self._advance_trim(now)

    def _on_attitude_target(self, message: Any, now: float) -> None:
        if message.get_srcComponent() != 1:
            return
        thrust = float(message.thrust)
        if not (math.isfinite(thrust) and 0.0 < thrust <= 1.0):
            self.counters["attitude_targets_without_thrust"] += 1  # PX4 before any attitude setpoint: 0
            return
        self._attitude_setpoint = (thrust, int(message.time_boot_ms))

    def hover_thrust_norm(self) -> float | None:
        """The normalised thrust of the autopilot's own last attitude setpoint (ATTITUDE_TARGET)
        when it is less than HOVER_SETPOINT_MAX_AGE_MS old on the vehicle's clock: what the
        vehicle's position loop holds it with (PX4 in HOLD or POSCTL). None when there is none, or
        it is stale (PX4 in rate OFFBOARD, another controller's, keeps its last one)."""
        if self._attitude_setpoint is None:
            return None
        thrust, stamp_ms = self._attitude_setpoint
        age_ms = self._boot_ms_high - stamp_ms
        return thrust if 0 <= age_ms <= HOVER_SETPOINT_MAX_AGE_MS else None

    def _on_param_value(self, message: Any, now: float) -> None:
        """A required parameter's value: confirmed when it is what the profile needs, else set."""
        required = self._params_wanted.get(str(message.param_id).rstrip("\x00"))
        if required is None or message.get_srcComponent() != 1:
            return
        current = float(message.param_value)
        is_int = message.param_type != mav.MAV_PARAM_TYPE_REAL32
        if is_int and self.autopilot.bytewise_params:
            current = float(struct.unpack("<i", struct.pack("<f", current))[0])
        wanted = required.wanted(current)
        if current == wanted:
            del self._params_wanted[required.name]
            self.counters[f"param_confirmed:{required.name}"] += 1
            if not self._params_wanted:
                self.prepared, self._next_param_s = True, math.inf
                self._events.append(VehicleReady(self.autopilot.name))
            return
        wire = wanted
        if is_int and self.autopilot.bytewise_params:
            wire = float(struct.unpack("<f", struct.pack("<i", int(wanted)))[0])
        set_message = self._codec.param_set_encode(
            self.target_sysid, 1, required.name.encode(), wire, message.param_type
        )
        self._send(set_message, _COMMAND)
        self.counters[f"param_set:{required.name}"] += 1
        self._next_param_s = now + PARAM_RETRY_S

    def _on_statustext(self, message: Any, now: float) -> None:
        text = message.text if isinstance(message.text, str) else bytes(message.text).decode(errors="replace")
        self._events.append(StatusText(message.severity, text.rstrip("\x00")))
