"""The telemetry messages every autopilot personality sends, encoded from the estimator's view.

Pure functions of (codec, view, times): PX4 and ArduCopter send the same messages with the same
fields for these; what differs between them (heartbeat, mode numbers, which messages stream at
what rate, SYS_STATUS's arming bit) stays in the personality.
"""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import common as mav

from mhg_geometry.rotations import euler_from_quaternion, rotation_from_unit_quaternion, yaw_from_quaternion
from vehicle_sim.autopilot.demand import VehicleView
from vehicle_sim.model import FloatArray

HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M = 47.397742, 8.545594, 488.0
"""The geodetic origin the local frame is reported against (PX4 SITL's default home)."""
EARTH_RADIUS_M = 6_378_137.0


def attitude(codec: mav.MAVLink, view: VehicleView, boot_ms: int) -> Any:
    """ATTITUDE: Euler angles (rad) and body rates (rad/s)."""
    roll, pitch, yaw = (float(a) for a in euler_from_quaternion(view.q_wxyz))
    w = view.rates_frd_rad_s
    return codec.attitude_encode(boot_ms, roll, pitch, yaw, w[0], w[1], w[2])


def attitude_quaternion(codec: mav.MAVLink, view: VehicleView, boot_ms: int) -> Any:
    """ATTITUDE_QUATERNION: q (w, x, y, z; body FRD to NED) and body rates."""
    q, w = view.q_wxyz, view.rates_frd_rad_s
    return codec.attitude_quaternion_encode(boot_ms, q[0], q[1], q[2], q[3], w[0], w[1], w[2], [0.0] * 4)


def local_position(codec: mav.MAVLink, view: VehicleView, boot_ms: int) -> Any:
    """LOCAL_POSITION_NED: position (m) and velocity (m/s)."""
    p, v = view.position_ned_m, view.velocity_ned_m_s
    return codec.local_position_ned_encode(boot_ms, p[0], p[1], p[2], v[0], v[1], v[2])


def global_position(codec: mav.MAVLink, view: VehicleView, home_ned_m: FloatArray, boot_ms: int) -> Any:
    """GLOBAL_POSITION_INT: the local position on a flat earth around the home location."""
    p, v = view.position_ned_m, view.velocity_ned_m_s
    lat = HOME_LAT_DEG + math.degrees(p[0] / EARTH_RADIUS_M)
    lon = HOME_LON_DEG + math.degrees(p[1] / (EARTH_RADIUS_M * math.cos(math.radians(HOME_LAT_DEG))))
    heading = int(math.degrees(float(yaw_from_quaternion(view.q_wxyz))) % 360 * 100)
    altitude_mm = int((HOME_ALT_M - p[2]) * 1000)
    relative_mm = int((home_ned_m[2] - p[2]) * 1000)
    velocity_cm_s = [int(c * 100) for c in v]
    return codec.global_position_int_encode(
        boot_ms, int(lat * 1e7), int(lon * 1e7), altitude_mm, relative_mm, *velocity_cm_s, heading
    )


def highres_imu(codec: mav.MAVLink, view: VehicleView, boot_us: int) -> Any:
    """HIGHRES_IMU: specific force, rates, a plausible magnetic field and barometer."""
    a, w = view.accel_frd_m_s2, view.rates_frd_rad_s
    altitude = HOME_ALT_M - view.position_ned_m[2]
    mag = (0.2, 0.0, 0.4)  # gauss, a plausible field for the home location
    return codec.highres_imu_encode(boot_us, *a, *w, *mag, 1013.25, 0.0, altitude, 25.0, 0b111111111111)


def odometry(codec: mav.MAVLink, view: VehicleView, boot_us: int) -> Any:
    """ODOMETRY: pose in LOCAL_NED, velocity in BODY_FRD, covariances unknown (NaN first)."""
    p, q, w = view.position_ned_m, view.q_wxyz, view.rates_frd_rad_s
    v_body = rotation_from_unit_quaternion(q).T @ view.velocity_ned_m_s
    nan21 = [math.nan] + [0.0] * 20
    return codec.odometry_encode(
        boot_us, mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_BODY_FRD, p[0], p[1], p[2], list(q),
        v_body[0], v_body[1], v_body[2], w[0], w[1], w[2], nan21, nan21, 0, mav.MAV_ESTIMATOR_TYPE_VIO, 100,
    )  # fmt: skip


def sys_status(codec: mav.MAVLink, position_ok: bool, armable: bool) -> Any:
    """SYS_STATUS: sensors present and healthy, PREARM_CHECK healthy when arming would pass."""
    sensors = mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
    sensors |= mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    if position_ok:
        sensors |= mav.MAV_SYS_STATUS_SENSOR_GPS
    health = sensors | (mav.MAV_SYS_STATUS_PREARM_CHECK if armable else 0)
    present = sensors | mav.MAV_SYS_STATUS_PREARM_CHECK
    load_permille, voltage_mv, current_ca, remaining_pct = 150, 16200, 1000, 90
    return codec.sys_status_encode(
        present, present, health, load_permille, voltage_mv, current_ca, remaining_pct, 0, 0, 0, 0, 0, 0
    )


def extended_sys_state(codec: mav.MAVLink, landed_state: int) -> Any:
    """EXTENDED_SYS_STATE: a multicopter (no VTOL state) and its MAV_LANDED_STATE."""
    return codec.extended_sys_state_encode(mav.MAV_VTOL_STATE_UNDEFINED, landed_state)


def battery_status(codec: mav.MAVLink) -> Any:
    """BATTERY_STATUS: a healthy 4S LiPo (the simulator models no battery)."""
    return codec.battery_status_encode(0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LIPO, 2500,
                                       [4050] * 4 + [65535] * 6, 1000, -1, -1, 90)  # fmt: skip


def home_position(codec: mav.MAVLink, home_ned_m: FloatArray) -> Any:
    """HOME_POSITION: where the vehicle armed, geodetic and local."""
    h = home_ned_m
    return codec.home_position_encode(
        int(HOME_LAT_DEG * 1e7), int(HOME_LON_DEG * 1e7), int((HOME_ALT_M - h[2]) * 1000),
        h[0], h[1], h[2], [1.0, 0, 0, 0], 0, 0, 0,
    )  # fmt: skip
