"""ArduCopter's personality for a simulated vehicle: modes, arming, GUIDED attitude targets, streams.

What it models is written down with its sources in docs/ardupilot-conformance.md (ArduCopter
4.5/4.6); the autopilot-neutral MAVLink machinery is ``endpoint.MavlinkEndpoint``.

Theory of operation.
  * Identity: HEARTBEAT type quadrotor, autopilot ARDUPILOTMEGA, custom_mode = the mode number
    (STABILIZE 0 at boot), base_mode = CUSTOM | STABILIZE | MANUAL_INPUT (+ GUIDED in the
    position modes, + SAFETY_ARMED), system_status STANDBY on the ground, ACTIVE in the air,
    CRITICAL while a failsafe is active (GCS_MAVLink_Copter.cpp base_mode, vehicle_system_status).
  * Modes: DO_SET_MODE / SET_MODE with the custom-mode flag; a mode that needs a position
    estimate is refused without one ("Mode change to GUIDED failed: requires position") with
    MAV_RESULT_FAILED; so is an unknown number.
  * Arming (ARM_DISARM 1): refused with MAV_RESULT_FAILED and a "PreArm: ..." STATUSTEXT when
    ARMING_CHECK asks for RC (no RC exists here) or for a position the mode needs; in a mode
    that does not allow arming ("Arm: Mode not armable") even when forced. param2 = 2989 forces
    past the pre-arm checks (unlike PX4, whose force value never bypasses them). Disarm in the air
    is refused unless param2 = 21196; auto-disarm DISARM_DELAY s after landing; LAND disarms on
    touchdown.
  * GUIDED and GUIDED_NOGPS fly SET_ATTITUDE_TARGET (ModeGuided angle control): body rates (all
    three or none) or a unit quaternion, and ``thrust`` either as thrust (GUID_OPTIONS bit 3) or,
    by default, as a climb rate (0.5 holds, 1 climbs at WPNAV_SPEED_UP, 0 descends at
    WPNAV_SPEED_DN). Thrust as thrust is boosted by 1/cos(tilt) unless ATC_ANGLE_BOOST is 0.
    After GUID_TIMEOUT s without a target it levels, keeps its yaw and holds its altitude: it
    stays in GUIDED (there is no offboard-loss mode change as on PX4). Setpoints outside the
    guided modes are ignored.
  * Failsafes: the GCS failsafe (FS_GCS_ENABLE, off by default) on heartbeats from SYSID_MYGCS
    only, after FS_GCS_TIMEOUT; a position mode that loses its position estimate lands (the EKF
    failsafe's default action). External vision (ODOMETRY, LOCAL_FRD/BODY_FRD) gives a position
    estimate when VISO_TYPE = 1 and EK3_SRC1_POSXY = 6 (ExternalNav).
  * Streams: none but HEARTBEAT until asked, by REQUEST_DATA_STREAM (MAVProxy, Mission Planner)
    or SET_MESSAGE_INTERVAL (the gateway). Parameters travel C-cast (the number as a float).
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import Any, ClassVar

import numpy as np
from pymavlink.dialects.v20 import common as mav

from mhg_geometry.rotations import euler_from_quaternion, yaw_from_quaternion
from vehicle_sim.autopilot import telemetry
from vehicle_sim.autopilot.demand import OFF, Demand, DemandKind, VehicleView, return_to_home
from vehicle_sim.autopilot.endpoint import Address, Encoder, MavlinkEndpoint, ParamEncoding
from vehicle_sim.model import FloatArray


class CopterMode(IntEnum):
    """ArduCopter's flight modes by their custom_mode numbers (ArduCopter/mode.h)."""

    STABILIZE = 0
    ACRO = 1
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    CIRCLE = 7
    LAND = 9
    POSHOLD = 16
    BRAKE = 17
    GUIDED_NOGPS = 20
    SMART_RTL = 21


NEEDS_POSITION = frozenset(
    {CopterMode.AUTO, CopterMode.GUIDED, CopterMode.LOITER, CopterMode.RTL, CopterMode.CIRCLE,
     CopterMode.POSHOLD, CopterMode.BRAKE, CopterMode.SMART_RTL}
)  # fmt: skip
"""Modes whose requires_GPS() is true: refused, and left by the EKF failsafe, without a position."""
GUIDED_MODES = frozenset({CopterMode.GUIDED, CopterMode.GUIDED_NOGPS})
"""Modes that take SET_ATTITUDE_TARGET (in_guided_mode())."""
NOT_ARMABLE = frozenset(
    {CopterMode.AUTO, CopterMode.RTL, CopterMode.CIRCLE, CopterMode.LAND, CopterMode.BRAKE, CopterMode.SMART_RTL}
)
"""Modes whose allows_arming() is false for a GCS (AUTO without AUTO_OPTIONS)."""

FORCE_ARM, FORCE_DISARM = 2989, 21196
THRUST_AS_THRUST = 8
"""GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET's thrust is thrust, not a climb rate."""
ARMING_CHECK_ALL, ARMING_CHECK_GPS, ARMING_CHECK_RC = 1, 8, 64
EXTERNAL_NAV = 6
"""EK3_SRC1_POSXY for external navigation (vision, mocap)."""
MASK_ROLL_RATE_IGNORE, MASK_PITCH_RATE_IGNORE, MASK_YAW_RATE_IGNORE = 1, 2, 4
MASK_THROTTLE_IGNORE, MASK_ATTITUDE_IGNORE = 64, 128

DEFAULT_PARAMS: dict[str, float] = {
    "SYSID_THISMAV": 1.0,
    "SYSID_MYGCS": 255.0,
    "GUID_OPTIONS": 0.0,
    "GUID_TIMEOUT": 3.0,
    "ARMING_CHECK": 1.0,
    "DISARM_DELAY": 10.0,
    "FS_GCS_ENABLE": 0.0,
    "FS_GCS_TIMEOUT": 5.0,
    "WPNAV_SPEED_UP": 250.0,
    "WPNAV_SPEED_DN": 150.0,
    "LAND_SPEED": 50.0,
    "RTL_ALT": 1500.0,
    "ATC_ANGLE_BOOST": 1.0,
    "MOT_THST_HOVER": 0.35,
    "MOT_THST_EXPO": 0.65,
    "EK3_SRC1_POSXY": 3.0,
    "VISO_TYPE": 0.0,
}
"""ArduCopter 4.5's defaults for the parameters modelled (WPNAV speeds and LAND_SPEED in cm/s,
RTL_ALT in cm; MOT_THST_* are set from the airframe by the simulator)."""
INT_PARAMS = frozenset(
    ("SYSID_THISMAV", "SYSID_MYGCS", "GUID_OPTIONS", "ARMING_CHECK", "DISARM_DELAY", "FS_GCS_ENABLE",
     "LAND_SPEED", "RTL_ALT", "ATC_ANGLE_BOOST", "EK3_SRC1_POSXY", "VISO_TYPE")
)  # fmt: skip

DATA_STREAMS: dict[int, tuple[int, ...]] = {
    mav.MAV_DATA_STREAM_RAW_SENSORS: (mav.MAVLINK_MSG_ID_HIGHRES_IMU,),
    mav.MAV_DATA_STREAM_EXTENDED_STATUS: (mav.MAVLINK_MSG_ID_SYS_STATUS, mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE),
    mav.MAV_DATA_STREAM_POSITION: (mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    mav.MAV_DATA_STREAM_EXTRA1: (mav.MAVLINK_MSG_ID_ATTITUDE,),
    mav.MAV_DATA_STREAM_EXTRA3: (mav.MAVLINK_MSG_ID_BATTERY_STATUS,),
}
"""REQUEST_DATA_STREAM's groups (ArduCopter's SRn_* streams) as far as the simulator has the messages."""
CAPABILITIES = ("MISSION_FLOAT", "MISSION_INT", "COMMAND_INT", "SET_ATTITUDE_TARGET", "MAVLINK2", "PARAM_ENCODE_C_CAST")
"""ArduCopter's capability bits that the simulator implements (it also claims position targets,
flight termination, FTP and more: not implemented here, so not advertised)."""
VERSION = (4 << 24) | (5 << 16) | (7 << 8) | 0xFF
"""4.5.7, official release."""


class ArduCopterEndpoint(MavlinkEndpoint):
    """One vehicle's ArduCopter personality (see the module docstring)."""

    default_params = DEFAULT_PARAMS
    int_params = INT_PARAMS
    sysid_param = "SYSID_THISMAV"
    param_encoding = ParamEncoding.C_CAST
    onboard_streams_hz: ClassVar[dict[int, float]] = {}  # nothing streams until asked
    normal_streams_hz: ClassVar[dict[int, float]] = {}
    unsigned_allowed = frozenset((mav.MAVLINK_MSG_ID_HEARTBEAT, mav.MAVLINK_MSG_ID_RADIO_STATUS))

    def __init__(
        self,
        sysid: int,
        links: list[tuple[str, bool, Address]],
        now: float,
        **endpoint: Any,
    ) -> None:
        """``endpoint``: MavlinkEndpoint's (``position_estimate`` among them: without its own
        position, the vehicle has one only from fused external vision, VISO_TYPE and EK3_SRC1_POSXY)."""
        self.mode = CopterMode.STABILIZE
        self.mode_entered_s = now
        self.anchor_ned_m: FloatArray | None = None
        self.landed_since_s: float | None = now
        self.target: Demand | None = None
        self.target_s = -math.inf
        self.climb_m_s: float | None = None
        self.last_gcs_heartbeat_s = now
        self.failsafe: str | None = None
        self._target_seq = 0
        self._rtl_phase = "climb"
        super().__init__(sysid, links, now, **endpoint)

    # -- commands and messages ------------------------------------------------------------------

    def _vehicle_command(self, link_index: int, message: Any, command: int, p: list[float], now: float) -> bool:
        if command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            self._ack(link_index, message, self._arm_disarm(p[0], p[1], now))
        elif command == mav.MAV_CMD_DO_SET_MODE:
            self._ack(link_index, message, self._set_mode(p[0], p[1], now))
        elif command == mav.MAV_CMD_NAV_LAND:
            self._ack(link_index, message, self._set_mode(1.0, float(CopterMode.LAND), now))
        else:
            return False
        return True

    def _on_heartbeat(self, link_index: int, message: Any, now: float) -> None:
        if message.get_srcSystem() == int(self.params["SYSID_MYGCS"]):
            self.last_gcs_heartbeat_s = now

    def _on_set_mode(self, link_index: int, message: Any, now: float) -> None:
        if message.target_system not in (0, self.sysid):
            return
        result = self._set_mode(float(message.base_mode), float(message.custom_mode), now)
        self._ack(link_index, message, result, command=mav.MAV_CMD_DO_SET_MODE)

    def _on_request_data_stream(self, link_index: int, message: Any, now: float) -> None:
        """The legacy stream request: a group at req_message_rate Hz (0 or stop: off)."""
        if message.target_system not in (0, self.sysid):
            return
        groups = list(DATA_STREAMS) if message.req_stream_id == mav.MAV_DATA_STREAM_ALL else [message.req_stream_id]
        hz = float(message.req_message_rate) if message.start_stop else 0.0
        link = self.links[link_index]
        for group in groups:
            for msg_id in DATA_STREAMS.get(group, ()):
                if hz > 0:
                    link.intervals_s[msg_id] = 1.0 / hz
                    link.next_due_s[msg_id] = now
                else:
                    link.intervals_s.pop(msg_id, None)
                    link.next_due_s.pop(msg_id, None)
        self.counters["data_streams_requested"] += 1

    def _on_set_attitude_target(self, link_index: int, message: Any, now: float) -> None:
        """ModeGuided's angle control (GCS_MAVLink_Copter.cpp handle_message_set_attitude_target)."""
        if not self._addressed_to_me(message.target_system, message.target_component):
            self.counters["setpoints_not_for_us"] += 1
            return
        self._note_setpoint_source(message, now)
        if self.mode not in GUIDED_MODES:
            self.counters["setpoints_outside_guided"] += 1
            return
        values = [*message.q, message.body_roll_rate, message.body_pitch_rate, message.body_yaw_rate, message.thrust]
        mask = message.type_mask
        rate_bits = [bool(mask & b) for b in (MASK_ROLL_RATE_IGNORE, MASK_PITCH_RATE_IGNORE, MASK_YAW_RATE_IGNORE)]
        q = np.array(message.q, dtype=float)
        if (
            not all(math.isfinite(v) for v in values)
            or mask & MASK_THROTTLE_IGNORE
            or (not mask & MASK_ATTITUDE_IGNORE and abs(float(q @ q) - 1.0) > 1e-3)
            or (any(rate_bits) and not all(rate_bits))
        ):
            self.counters["setpoints_refused"] += 1
            self._guided_init(now)  # ArduCopter: copter.mode_guided.init(true), a stop
            return
        rates = np.zeros(3) if all(rate_bits) else np.array(values[4:7], dtype=float)
        self._target_seq += 1
        if self.params["GUID_OPTIONS"] and int(self.params["GUID_OPTIONS"]) & THRUST_AS_THRUST:
            thrust, self.climb_m_s = min(1.0, max(-1.0, float(message.thrust))), None
        else:
            t = min(1.0, max(0.0, float(message.thrust)))
            up, down = self.params["WPNAV_SPEED_UP"] / 100, self.params["WPNAV_SPEED_DN"] / 100
            self.climb_m_s = (t - 0.5) * 2.0 * (up if t > 0.5 else down)
            thrust = 0.0
        if mask & MASK_ATTITUDE_IGNORE:
            self.target = Demand(DemandKind.RATES, rates, max(0.0, thrust), setpoint_seq=self._target_seq)
        else:
            self.target = Demand(DemandKind.ATTITUDE, rates, max(0.0, thrust), q / math.sqrt(float(q @ q)))
        self.target_s = now
        self.counters["setpoints_in"] += 1

    def _on_odometry(self, link_index: int, message: Any, now: float) -> None:
        """AP_VisualOdom over MAVLink takes LOCAL_FRD poses with BODY_FRD velocities."""
        if message.frame_id != mav.MAV_FRAME_LOCAL_FRD or message.child_frame_id != mav.MAV_FRAME_BODY_FRD:
            self.counters["odometry_frame_refused"] += 1
            return
        if not all(math.isfinite(v) for v in (message.x, message.y, message.z, *message.q)):
            self.counters["odometry_rejected"] += 1
            return
        self.counters["odometry_accepted"] += 1
        if int(self.params["VISO_TYPE"]) == 1 and int(self.params["EK3_SRC1_POSXY"]) == EXTERNAL_NAV:
            self.external_vision_s = now

    # -- modes and arming ---------------------------------------------------------------------

    def _set_mode(self, base_mode: float, number: float, now: float) -> int:
        if not (math.isfinite(base_mode) and math.isfinite(number)) or not int(base_mode) & 1:
            return int(mav.MAV_RESULT_FAILED)
        try:
            mode = CopterMode(int(number))
        except ValueError:
            self._statustext(f"Mode change to {int(number)} failed: unknown mode")
            return int(mav.MAV_RESULT_FAILED)
        if mode in NEEDS_POSITION and not self.position_estimate:
            self._statustext(f"Mode change to {mode.name} failed: requires position")
            return int(mav.MAV_RESULT_FAILED)
        self._enter(mode, now)
        return int(mav.MAV_RESULT_ACCEPTED)

    def _enter(self, mode: CopterMode, now: float) -> None:
        if mode is self.mode:
            return
        self.mode, self.mode_entered_s = mode, now
        self.anchor_ned_m = self.view.position_ned_m.copy()
        self._rtl_phase = "climb"
        if mode in GUIDED_MODES:
            self._guided_init(now)
        self.counters[f"mode:{mode.name}"] += 1

    def _guided_init(self, now: float) -> None:
        """Entering GUIDED (or a refused target): hold here, level, no climb, until a target comes."""
        self.target, self.climb_m_s, self.target_s = None, 0.0, -math.inf

    def _arm_refusal(self, forced: bool) -> str | None:
        if self.mode in NOT_ARMABLE:
            return "Arm: Mode not armable"
        if forced:
            return None
        check = int(self.params["ARMING_CHECK"])
        if check & (ARMING_CHECK_ALL | ARMING_CHECK_RC):
            return "PreArm: RC not found"  # no RC receiver exists in the simulator
        if self.mode in NEEDS_POSITION and not self.position_estimate and check & (ARMING_CHECK_ALL | ARMING_CHECK_GPS):
            return "PreArm: Need Position Estimate"
        return None

    def _arm_disarm(self, p1: float, p2: float, now: float) -> int:
        value = round(p1) if math.isfinite(p1) else -1
        magic = round(p2) if math.isfinite(p2) else 0
        if value == 1:
            if self.armed:
                return int(mav.MAV_RESULT_ACCEPTED)
            refusal = self._arm_refusal(forced=magic == FORCE_ARM)
            if refusal is not None:
                self._statustext(refusal)
                self.counters["arming_refused"] += 1
                return int(mav.MAV_RESULT_FAILED)
            self.armed, self.home_ned_m = True, self.view.position_ned_m.copy()
            self.last_gcs_heartbeat_s = now
            self.counters["armed"] += 1
            return int(mav.MAV_RESULT_ACCEPTED)
        if value == 0:
            if self.armed and not self.view.landed and magic != FORCE_DISARM:
                return int(mav.MAV_RESULT_FAILED)  # "do not allow disarm via mavlink if we think we are flying"
            self._disarm("killed" if not self.view.landed else "disarmed")
            return int(mav.MAV_RESULT_ACCEPTED)
        return int(mav.MAV_RESULT_UNSUPPORTED)

    def _disarm(self, why: str) -> None:
        if self.armed:
            self.armed = False
            self.failsafe = None
            self.counters[why] += 1

    # -- the vehicle's side ---------------------------------------------------------------------

    def update_vehicle(self, view: VehicleView, now: float) -> None:
        self.view = view
        self._last_now = now
        if view.landed:
            self.landed_since_s = self.landed_since_s if self.landed_since_s is not None else now
        else:
            self.landed_since_s = None
        if not self.armed:
            return
        if self.mode in NEEDS_POSITION and not self.position_estimate:
            self.failsafe = "ekf"
            self._statustext("EKF failsafe: LAND")
            self._enter(CopterMode.LAND, now)
        fs_gcs = int(self.params["FS_GCS_ENABLE"])
        if fs_gcs and now - self.last_gcs_heartbeat_s > self.params["FS_GCS_TIMEOUT"] and self.failsafe != "gcs":
            self.failsafe = "gcs"
            self._statustext("GCS Failsafe")
            self._enter(CopterMode.RTL if fs_gcs == 1 and self.position_estimate else CopterMode.LAND, now)
        if self.landed_since_s is not None:
            landed_for = now - self.landed_since_s
            if self.mode is CopterMode.LAND and now - self.mode_entered_s > 1.0:
                self._disarm("disarmed_on_landing")
            elif (
                landed_for > self.params["DISARM_DELAY"]
                and now - self.mode_entered_s > self.params["DISARM_DELAY"]
                and (self.target is None or self._climb_or_thrust() <= 0)
            ):
                self._disarm("auto_disarm")

    def _climb_or_thrust(self) -> float:
        if self.climb_m_s is not None:
            return self.climb_m_s
        return self.target.thrust_norm if self.target is not None else 0.0

    def demand(self, now: float) -> Demand:
        if not self.armed:
            return OFF
        view, mode = self.view, self.mode
        yaw = float(yaw_from_quaternion(view.q_wxyz))
        anchor = self.anchor_ned_m if self.anchor_ned_m is not None else view.position_ned_m
        land_speed = self.params["LAND_SPEED"] / 100
        if mode in GUIDED_MODES:
            return self._guided_demand(now, yaw, anchor)
        if mode is CopterMode.LAND:
            xy = anchor if self.position_estimate else None
            return Demand(DemandKind.DESCEND, target_ned_m=xy, yaw_rad=yaw, descent_m_s=land_speed)
        if mode is CopterMode.RTL:
            return self._rtl_demand(yaw, land_speed)
        if mode in NEEDS_POSITION or mode is CopterMode.ALT_HOLD:
            return Demand(DemandKind.POSITION, target_ned_m=anchor, yaw_rad=yaw)
        # STABILIZE, ACRO: the pilot's throttle, which no RC gives: down, level.
        return Demand(DemandKind.DESCEND, target_ned_m=None, yaw_rad=yaw, descent_m_s=land_speed)

    def _guided_demand(self, now: float, yaw: float, anchor: FloatArray) -> Demand:
        timed_out = now - self.target_s > max(self.params["GUID_TIMEOUT"], 0.1)
        if self.target is None or timed_out:
            if self.target is not None:
                self.counters["guided_timeouts"] += 1
                self.target = None
                self.climb_m_s = 0.0
            if self.mode is CopterMode.GUIDED and self.target_s == -math.inf:
                return Demand(DemandKind.POSITION, target_ned_m=anchor, yaw_rad=yaw)  # velocity zero: stays put
            if self.view.landed:
                return OFF  # landed with no climb: the motors idle (make_safe_ground_handling)
            level = np.array([math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)])
            return Demand(DemandKind.ATTITUDE, np.zeros(3), 0.0, level, climb_m_s=0.0)
        if self.view.landed and self._climb_or_thrust() <= 0:
            return OFF  # a take-off needs a positive climb rate or thrust
        target = self.target
        if self.climb_m_s is not None:
            return Demand(target.kind, target.rates_frd_rad_s, 0.0, target.q_wxyz, climb_m_s=self.climb_m_s,
                          setpoint_seq=target.setpoint_seq)  # fmt: skip
        if int(self.params["ATC_ANGLE_BOOST"]):
            roll, pitch, _ = (float(a) for a in euler_from_quaternion(self.view.q_wxyz))
            cos_tilt = math.cos(roll) * math.cos(pitch)
            boosted = target.thrust_norm * min(1.0, max(0.0, 10 * cos_tilt)) / max(cos_tilt, 0.1)
            return Demand(target.kind, target.rates_frd_rad_s, min(1.0, boosted), target.q_wxyz,
                          setpoint_seq=target.setpoint_seq)  # fmt: skip
        return target

    def _rtl_demand(self, yaw: float, land_speed: float) -> Demand:
        self._rtl_phase, demand = return_to_home(
            self._rtl_phase, self.view.position_ned_m, self.home_ned_m, self.params["RTL_ALT"] / 100, yaw, land_speed
        )
        return demand

    # -- output ---------------------------------------------------------------------------------

    def heartbeat(self, codec: mav.MAVLink) -> Any:
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
        base |= mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if self.mode in NEEDS_POSITION:
            base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        if self.failsafe is not None:
            status = mav.MAV_STATE_CRITICAL
        elif self.view.landed:
            status = mav.MAV_STATE_STANDBY
        else:
            status = mav.MAV_STATE_ACTIVE
        return codec.heartbeat_encode(
            mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, base, int(self.mode), status
        )

    def _make_encoders(self) -> dict[int, Encoder]:
        return {
            **super()._make_encoders(),
            mav.MAVLINK_MSG_ID_SYS_STATUS: lambda codec, now: telemetry.sys_status(
                codec, self.position_estimate, self._arm_refusal(forced=False) is None
            ),
            mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: lambda codec, now: telemetry.extended_sys_state(
                codec, self._landed_state()
            ),
            mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
        }

    def _landed_state(self) -> int:
        if self.view.landed:
            return int(mav.MAV_LANDED_STATE_ON_GROUND)
        if self.mode is CopterMode.LAND or (self.mode is CopterMode.RTL and self._rtl_phase == "land"):
            return int(mav.MAV_LANDED_STATE_LANDING)
        return int(mav.MAV_LANDED_STATE_IN_AIR)

    def _autopilot_version(self, codec: mav.MAVLink, now: float) -> Any:
        caps = 0
        for name in CAPABILITIES:
            caps |= getattr(mav, f"MAV_PROTOCOL_CAPABILITY_{name}")
        return codec.autopilot_version_encode(
            caps, VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, self.sysid, [0] * 18
        )
