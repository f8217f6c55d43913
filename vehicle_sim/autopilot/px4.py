"""PX4's personality for a simulated vehicle: its commander, modes, setpoints, streams and parameters.

It follows px4-conformance.md (section 10 is the checklist); the autopilot-neutral MAVLink
machinery (links, signing, streams, the parameter protocol) is ``endpoint.MavlinkEndpoint``.

Theory of operation.
  * Commander: the user's intended mode, the effective mode (the intended one, or a failsafe
    fallback), armed state and its rules (checks that the force value never bypasses, no normal
    disarm in the air, kill, auto-disarm), the offboard signal (SET_ATTITUDE_TARGET with attitude
    or roll and pitch rates, SET_POSITION_TARGET_* with a position, velocity or acceleration;
    tracked in every mode, lost after COM_OF_LOSS_T) and the loss failsafe with PX4's defaults.
  * Manual control: no RC or joystick is ever connected, as in PX4 SITL (its startup sets
    COM_RC_IN_MODE 1 and nobody streams MANUAL_CONTROL). PX4 then treats manual control as
    optional for arming (HealthAndArmingChecks/checks/rcAndDataLinkCheck.cpp: ``rc_is_optional``)
    and ignores the loss of what it never had (failsafe.cpp: ``_manual_control_lost_at_arming``),
    so arming in the boot mode, POSCTL, is accepted, as MAVSDK's offboard examples expect; with
    centred (absent) sticks POSCTL holds its position.
  * Parameters travel byte-wise (the INT32's bytes in the float), as PX4 advertises.
  * It never applies setpoints outside OFFBOARD.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mav

from mhg_geometry.rotations import quaternion_from_rotation, rotation_from_unit_quaternion, yaw_from_quaternion
from vehicle_sim.autopilot import telemetry
from vehicle_sim.autopilot.demand import OFF as _OFF
from vehicle_sim.autopilot.demand import Demand, DemandKind, VehicleView, return_to_home
from vehicle_sim.autopilot.endpoint import Address, Encoder, MavlinkEndpoint, ParamEncoding
from vehicle_sim.autopilot.px4_modes import FALLBACK_CHAIN, Mode, mode_from_numbers
from vehicle_sim.model import FloatArray

FORCE_MAGIC = 21196
MASK_ROLL_RATE_IGNORE, MASK_PITCH_RATE_IGNORE, MASK_YAW_RATE_IGNORE = 1, 2, 4
MASK_THROTTLE_IGNORE, MASK_ATTITUDE_IGNORE = 64, 128

UNSIGNED_ALLOWED = frozenset(
    (
        mav.MAVLINK_MSG_ID_HEARTBEAT,
        mav.MAVLINK_MSG_ID_RADIO_STATUS,
        mav.MAVLINK_MSG_ID_ADSB_VEHICLE,
        mav.MAVLINK_MSG_ID_COLLISION,
    )
)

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


PX4_CAPABILITIES_IMPLEMENTED = (
    "MISSION_FLOAT", "PARAM_FLOAT", "MISSION_INT", "COMMAND_INT", "PARAM_ENCODE_BYTEWISE", "SET_ATTITUDE_TARGET",
    "MAVLINK2", "MISSION_FENCE", "MISSION_RALLY",
)  # fmt: skip
"""PX4 also advertises FTP, SET_POSITION_TARGET_LOCAL_NED, SET_ACTUATOR_TARGET and FLIGHT_TERMINATION
(mavlink_main.cpp, send_autopilot_capabilities); the simulator has no file server, flies no
position setpoints, no actuator targets and no DO_FLIGHTTERMINATION, so it does not claim them.
The mission capabilities stand for an empty mission store: lists download as empty, uploads are
refused with MAV_MISSION_NO_SPACE."""


class Px4Endpoint(MavlinkEndpoint):
    """One vehicle's PX4 personality (see the module docstring)."""

    default_params = DEFAULT_PARAMS
    int_params = INT_PARAMS
    sysid_param = "MAV_SYS_ID"
    param_encoding = ParamEncoding.BYTEWISE
    onboard_streams_hz = ONBOARD_STREAMS_HZ
    normal_streams_hz = NORMAL_STREAMS_HZ
    unsigned_allowed = UNSIGNED_ALLOWED

    def __init__(
        self,
        sysid: int,
        links: list[tuple[str, bool, Address]],
        now: float,
        **endpoint: Any,
    ) -> None:
        """``endpoint``: MavlinkEndpoint's (``position_estimate`` among them: without its own
        position, the vehicle has one only from fused external vision, ODOMETRY with EKF2_EV_CTRL)."""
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
        self.last_gcs_heartbeat_s = -math.inf
        self._rtl_phase = "climb"
        super().__init__(sysid, links, now, **endpoint)

    # -- commands and messages ------------------------------------------------------------------

    def _command_long_refused(self, params: list[float]) -> bool:
        return abs(params[4] - 2**31) < 2 and abs(params[5] - 2**31) < 2

    def _vehicle_command(self, link_index: int, message: Any, command: int, p: list[float], now: float) -> bool:
        if command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            result = self._arm_disarm(p[0], p[1], now)
            if result is not None:
                self._ack(link_index, message, result)
        elif command == mav.MAV_CMD_DO_SET_MODE:
            self._ack(link_index, message, self._set_mode(p[0], p[1], p[2], now))
        elif command == mav.MAV_CMD_NAV_TAKEOFF:
            ok = self.armed and self._can_run(Mode.TAKEOFF, now)
            if ok:
                self._enter(Mode.TAKEOFF, now)
            self._ack(link_index, message, mav.MAV_RESULT_ACCEPTED if ok else mav.MAV_RESULT_TEMPORARILY_REJECTED)
        elif command == mav.MAV_CMD_NAV_LAND:
            self._enter(Mode.LAND, now)
            self._ack(link_index, message, mav.MAV_RESULT_ACCEPTED)
        else:
            return False
        return True

    def _on_heartbeat(self, link_index: int, message: Any, now: float) -> None:
        if message.type == mav.MAV_TYPE_GCS:
            self.last_gcs_heartbeat_s = now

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
        self._note_setpoint_source(message, now)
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
            if self.effective is Mode.OFFBOARD:  # PX4 publishes the attitude setpoint only in OFFBOARD
                self.attitude_setpoint_flown(rotation_from_unit_quaternion(q / norm), thrust, now)
        else:
            yaw = 0.0 if mask & MASK_YAW_RATE_IGNORE else float(message.body_yaw_rate)
            rate_vector = np.array([message.body_roll_rate, message.body_pitch_rate, yaw], dtype=float)
            self.last_setpoint = Demand(DemandKind.RATES, rate_vector, thrust, setpoint_seq=self._setpoint_seq)

    def _on_set_position_target_local_ned(self, link_index: int, message: Any, now: float) -> None:
        if not self._addressed_to_me(message.target_system, message.target_component):
            return
        self._note_setpoint_source(message, now)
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

    # -- commander --------------------------------------------------------------------------------

    def _offboard_signal(self, now: float) -> bool:
        return now - self.offboard_signal_s < self.params["COM_OF_LOSS_T"]

    def _can_run(self, mode: Mode, now: float) -> bool:
        # Manual control is not a can-run requirement (failsafe/framework.cpp modeCanRun: "handled
        # separately", by the manual-control-loss failsafe), so the pilot modes can run here.
        if mode.needs_local_position and not self.position_estimate:
            return False
        if mode is Mode.OFFBOARD:
            return self._offboard_signal(now)
        return mode is not Mode.MISSION

    def _arm_refusal(self, now: float) -> str | None:
        mode = self.effective
        if mode is Mode.OFFBOARD and not self._offboard_signal(now):
            return "Arming denied: No offboard signal"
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
        if mode in (Mode.HOLD, Mode.POSCTL, Mode.ALTCTL):  # the pilot modes with centred (absent) sticks hold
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
        p = self.view.position_ned_m
        if self._rtl_phase == "idle":
            return Demand(DemandKind.DESCEND, target_ned_m=p.copy(), yaw_rad=yaw, descent_m_s=land_speed)
        self._rtl_phase, demand = return_to_home(
            self._rtl_phase, p, self.home_ned_m, self.params["RTL_RETURN_ALT"], yaw, land_speed
        )
        return demand

    # -- output ---------------------------------------------------------------------------------

    def heartbeat(self, codec: mav.MAVLink) -> Any:
        return codec.heartbeat_encode(
            mav.MAV_TYPE_QUADROTOR,
            mav.MAV_AUTOPILOT_PX4,
            self.base_mode(),
            self.effective.custom_mode,
            self.system_status(),
        )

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

    def _make_encoders(self) -> dict[int, Encoder]:
        return {
            **super()._make_encoders(),
            mav.MAVLINK_MSG_ID_ATTITUDE_TARGET: self._attitude_target,
            mav.MAVLINK_MSG_ID_SYS_STATUS: lambda codec, now: telemetry.sys_status(
                codec, self.position_estimate, self._arm_refusal(now) is None
            ),
            mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
        }

    def _attitude_target(self, codec: mav.MAVLink, now: float) -> Any:
        """PX4's ATTITUDE_TARGET stream: the last attitude setpoint's q and thrust, stamped with
        when it was flown (so in pure rate OFFBOARD they grow stale), and the latest body rates."""
        attitude, s = self.attitude_setpoint, self.last_setpoint
        if attitude is None and s is None:
            return None
        rates = s.rates_frd_rad_s.tolist() if s is not None and s.kind is DemandKind.RATES else [0.0, 0.0, 0.0]
        if attitude is None:
            return codec.attitude_target_encode(0, 0, [0.0] * 4, *rates, 0.0)  # PX4: a setpoint never published
        r, thrust, when = attitude
        return codec.attitude_target_encode(
            self._boot_ms(when), 0, quaternion_from_rotation(r).tolist(), *rates, thrust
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
        return telemetry.extended_sys_state(codec, state)

    def _autopilot_version(self, codec: mav.MAVLink, now: float) -> Any:
        caps = 0
        for name in PX4_CAPABILITIES_IMPLEMENTED:
            caps |= getattr(mav, f"MAV_PROTOCOL_CAPABILITY_{name}")
        version = (1 << 24) | (16 << 16) | (0 << 8) | 0xFF  # 1.16.0, release
        return codec.autopilot_version_encode(
            caps, version, version, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0x26AC, 0x0011, self.sysid, [0] * 18
        )
