"""What differs, for the gateway, between the MAVLink autopilots it flies: identity, modes,
streams, and the parameters that give SET_ATTITUDE_TARGET the meaning the controller assumes.

The controller sends body rates and a normalised collective thrust (the share of the airframe's
maximum, through its thrust curve). PX4 takes that as it is in OFFBOARD. ArduCopter takes it in
GUIDED_NOGPS only with GUID_OPTIONS bit 3 (thrust, not a climb rate) and ATC_ANGLE_BOOST off (no
1/cos(tilt) boost of its own), so its profile makes the session check those parameters and set
them where they differ before the vehicle counts as ready (docs/ardupilot-conformance.md).
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mav


@dataclass(frozen=True, slots=True)
class RequiredParam:
    """A parameter the profile needs: bits to set (``set_bits``) or a value to have (``value``)."""

    name: str
    set_bits: int = 0
    value: float | None = None

    def wanted(self, current: float) -> float:
        """The value the vehicle must hold, given the one it reports."""
        if self.value is not None:
            return self.value
        return float(int(current) | self.set_bits)


@dataclass(frozen=True, slots=True)
class AutopilotProfile:
    """One autopilot as the session speaks to it."""

    name: str
    mav_autopilot: int
    """HEARTBEAT.autopilot that identifies the vehicle's autopilot."""
    offboard_mode: tuple[int, int]
    """The mode the gateway flies in, as ``decode_mode`` gives it."""
    px4_modes: bool
    """custom_mode is PX4's (sub << 24 | main << 16); else the number is the mode (ArduPilot)."""
    mode_names: dict[tuple[int, int], str]
    required_params: tuple[RequiredParam, ...] = ()
    requested_streams_hz: tuple[tuple[int, float], ...] = ()
    """Streams the autopilot does not send by default but the session reads, asked for on connect."""
    bytewise_params: bool = True
    """Integer parameters in the float field by their bytes (PX4) or as numbers (ArduPilot)."""

    def decode_mode(self, custom_mode: int) -> tuple[int, int]:
        """HEARTBEAT.custom_mode as (main, sub)."""
        if self.px4_modes:
            return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        return custom_mode, 0

    def mode_name(self, mode: tuple[int, int] | None) -> str:
        """A mode's name, or its numbers when the profile does not know it."""
        if mode is None:
            return "unknown"
        return self.mode_names.get(mode, f"{mode[0]}.{mode[1]}" if self.px4_modes else str(mode[0]))


ATTITUDE_STREAM_HZ = 25.0
"""The ATTITUDE_QUATERNION rate the gateway wants: asked of ArduPilot, and a PX4 that streams it
faster (its onboard link: 50 Hz) is asked down to it (MavlinkSession, with trim_telemetry). The
attitude telemetry is a fallback (a mocap gap of over 0.1 s) and the yaw offset's reference,
learnt once a tick from a telemetry at most 50 ms old: 25 Hz keeps one always that fresh on a
low-latency link. At 100 vehicles the 25 frames a second less per vehicle are 2500 datagrams a
second the gateway and vehicle_sim no longer handle."""

PX4 = AutopilotProfile(
    "px4",
    mav.MAV_AUTOPILOT_PX4,
    (6, 0),
    px4_modes=True,
    mode_names={
        (1, 0): "MANUAL",
        (2, 0): "ALTCTL",
        (3, 0): "POSCTL",
        (4, 2): "TAKEOFF",
        (4, 3): "HOLD",
        (4, 4): "MISSION",
        (4, 5): "RTL",
        (4, 6): "LAND",
        (5, 0): "ACRO",
        (6, 0): "OFFBOARD",
        (7, 0): "STABILIZED",
        (10, 0): "TERMINATION",
    },
    # Its own attitude setpoint's thrust, which a take-over engages from (2 Hz, as on PX4's
    # normal link; its SITL's GCS link sends 50).
    requested_streams_hz=((mav.MAVLINK_MSG_ID_ATTITUDE_TARGET, 2.0),),
)
ARDUPILOT = AutopilotProfile(
    "ardupilot",
    mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
    (20, 0),  # GUIDED_NOGPS: attitude targets without needing a position estimate
    px4_modes=False,
    mode_names={
        (0, 0): "STABILIZE",
        (1, 0): "ACRO",
        (2, 0): "ALT_HOLD",
        (3, 0): "AUTO",
        (4, 0): "GUIDED",
        (5, 0): "LOITER",
        (6, 0): "RTL",
        (7, 0): "CIRCLE",
        (9, 0): "LAND",
        (16, 0): "POSHOLD",
        (17, 0): "BRAKE",
        (20, 0): "GUIDED_NOGPS",
        (21, 0): "SMART_RTL",
    },
    required_params=(RequiredParam("GUID_OPTIONS", set_bits=8), RequiredParam("ATC_ANGLE_BOOST", value=0.0)),
    requested_streams_hz=(
        (mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, ATTITUDE_STREAM_HZ),
        (mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5.0),
    ),
    bytewise_params=False,
)
AUTOPILOTS = {p.name: p for p in (PX4, ARDUPILOT)}
"""The profiles by their config names (``[mavlink] autopilot``)."""
