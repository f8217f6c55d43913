"""The simulated autopilot's onboard control: the rate loop of eq. 11-12 and a small position loop.

Rate loop (200 Hz), for every vehicle at once:
  tau_d = I W_d' + W_d x I W - G_a(W_d),  tau = tau_d - K (W - W_d)      (eq. 11, 12)
with W_d the commanded rates and W_d' estimated from the incoming setpoint stream (the slope of
the last two setpoints; W_d then ramps along it for one setpoint interval, a first-order hold,
and holds). After a gap in the stream (a lost setpoint) there is no slope, hence no feedforward:
extrapolating across losses did more harm than the feedforward did good. The feedforward is an
option (off by default; docs/vehicle_sim.md says why). Collective thrust comes from the
normalised command through the airframe's thrust curve (T/T_max = (1 - f) s + f s^2, PX4's
THR_MDL_FAC form); rotor thrusts from the inverse mixer, clipped to what a rotor can give, and
rotor speeds from eq. 9 inverted.

The position loop stands in for PX4's own flight tasks in Hold, Land, Descend and Takeoff: an
acceleration command (PD on position or velocity) becomes a thrust vector, whose direction and
the commanded yaw give the attitude, and an attitude P loop gives the rates for the rate loop.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mhg_geometry.rotations import rotation_from_unit_quaternion
from vehicle_sim import physics_kernels as kernels
from vehicle_sim.model import FloatArray, VehicleModel
from vehicle_sim.physics import E3

RATE_GAIN_PER_S = np.array([30.0, 30.0, 12.0])
"""K = I diag(RATE_GAIN): the high-gain rate loop's bandwidth per axis (1/s)."""


class FleetRateLoop:
    """Eq. 11-12 for B vehicles as arrays, with the feedforward estimated from each setpoint stream.

    A vehicle's command changes at its stream's rate (``set_rates``, one row); the loop itself
    runs for every vehicle at once (``rotor_commands``), so its cost per vehicle falls with B.
    A vehicle without a command (``clear``, or none yet) gets its rotors stopped.
    """

    def __init__(self, models: Sequence[VehicleModel], feedforward: bool = False) -> None:
        count = len(models)
        self._feedforward = feedforward
        self._inverse_mixer = np.linalg.inv(np.array([m.mixer() for m in models]))  # (B, 4, 4)
        self._max_rotor_thrust = np.array([m.max_rotor_thrust_n for m in models])
        self._curve_f = np.array([m.thrust_model_factor for m in models])
        self._inertia = np.array([m.inertia_kg_m2 for m in models])
        self._rotor_inertia = np.array([m.rotor_inertia_kg_m2 for m in models])
        self._coeff = np.array([m.thrust_coeff for m in models])
        self._coeff_linear = np.array([m.thrust_coeff_linear for m in models])
        self._active = np.zeros(count, dtype=bool)
        self._rates = np.zeros((count, 3))
        self._thrust_n = np.zeros(count)
        self._accel = np.zeros((count, 3))
        self._time_s = np.zeros(count)
        self._hold_s = np.zeros(count)
        self._interval_s = np.zeros(count)

    def set_rates(
        self, vehicle: int, rates_frd_rad_s: FloatArray, thrust_norm: float, now: float, from_stream: bool = True
    ) -> None:
        """A new rate setpoint for one vehicle. From an external stream its slope against the
        previous one estimates W_d'; internal commands (``from_stream=False``, set every tick)
        carry no feedforward."""
        i = vehicle
        had = bool(self._active[i])
        accel = np.zeros(3)
        hold = 0.0
        dt = now - self._time_s[i]
        if had and self._feedforward and from_stream:
            # Only a regular stream tells a slope: after a gap (a lost setpoint) there is none.
            regular = self._interval_s[i] == 0.0 or dt <= 1.5 * self._interval_s[i]
            if 0.0 < dt <= 0.5 and regular:
                accel = np.clip((rates_frd_rad_s - self._rates[i]) / dt, -100.0, 100.0)
                hold = dt
        self._interval_s[i] = dt if had and from_stream else 0.0
        self._active[i] = True
        self._rates[i] = rates_frd_rad_s
        self._thrust_n[i] = self.collective_thrust_n(i, thrust_norm)
        self._accel[i] = accel
        self._time_s[i] = now
        self._hold_s[i] = hold

    def clear(self, vehicle: int) -> None:
        """Forget one vehicle's setpoint stream (disarm, mode change)."""
        self._active[vehicle] = False

    def collective_thrust_n(self, vehicle: int, thrust_norm: float) -> float:
        """The airframe's thrust curve: normalised command to collective newtons."""
        s = min(1.0, max(0.0, thrust_norm))
        f = float(self._curve_f[vehicle])
        return float(4.0 * self._max_rotor_thrust[vehicle] * ((1.0 - f) * s + f * s * s))

    def rotor_commands(self, rates_frd_rad_s: FloatArray, rotor_speed_rad_s: FloatArray, now: float) -> FloatArray:
        """Rotor speed commands (B, 4) for the present body rates (B, 3) and rotor speeds (B, 4)."""
        out = np.empty((len(self._active), 4))
        kernels.rate_loop_rows(
            np.ascontiguousarray(rates_frd_rad_s, dtype=np.float64),
            np.ascontiguousarray(rotor_speed_rad_s, dtype=np.float64),
            now,
            self._active,
            self._rates,
            self._accel,
            self._time_s,
            self._hold_s,
            self._thrust_n,
            self._inertia,
            self._rotor_inertia,
            RATE_GAIN_PER_S,
            self._inverse_mixer,
            self._max_rotor_thrust,
            self._coeff,
            self._coeff_linear,
            out,
        )
        return out


@dataclass(frozen=True, slots=True)
class PositionGains:
    """PD gains of the stand-in position loop and the attitude P gain."""

    kp_per_s2: float = 4.0
    kd_per_s: float = 3.5
    attitude_per_s: float = 8.0
    max_tilt_rad: float = 0.6


def thrust_norm_for(model: VehicleModel, thrust_n: float) -> float:
    """Invert the airframe's thrust curve."""
    ratio = min(1.0, max(0.0, thrust_n / (4.0 * model.max_rotor_thrust_n)))
    f = model.thrust_model_factor
    if f < 1e-9:
        return ratio
    return float(2.0 * ratio / ((1.0 - f) + np.sqrt((1.0 - f) ** 2 + 4.0 * f * ratio) + 1e-300))


@dataclass(frozen=True, slots=True)
class InternalCommand:
    """What the onboard position loop asks of the rate loop, and the attitude setpoint it flies
    towards (PX4's vehicle_attitude_setpoint: its thrust is what ATTITUDE_TARGET reports)."""

    rates_frd_rad_s: FloatArray
    thrust_norm: float
    r_setpoint: FloatArray
    """Its body-to-NED rotation (a quaternion only when reported, at the stream's rate)."""
    setpoint_thrust_norm: float
    """The thrust along the setpoint's own body z (the rate loop gets the share along today's)."""


def acceleration_to_rates(
    model: VehicleModel, q_wxyz: FloatArray, accel_ned_m_s2: FloatArray, yaw_rad: float, gains: PositionGains
) -> InternalCommand:
    """Body rates and normalised thrust that produce a desired NED acceleration at a desired yaw."""
    force = model.mass_kg * (accel_ned_m_s2 - model.gravity_m_s2 * E3)  # = -T R e3
    horizontal = np.linalg.norm(force[:2])
    limit = np.tan(gains.max_tilt_rad) * max(-force[2], 1e-6)
    if horizontal > limit:
        force[:2] *= limit / horizontal
    thrust = float(np.linalg.norm(force))
    z_body = -force / max(thrust, 1e-9)
    x_heading = np.array([np.cos(yaw_rad), np.sin(yaw_rad), 0.0])
    y_body = np.cross(z_body, x_heading)
    y_body /= np.linalg.norm(y_body)
    x_body = np.cross(y_body, z_body)
    r_d = np.column_stack((x_body, y_body, z_body))
    r = rotation_from_unit_quaternion(q_wxyz)
    error = r_d.T @ r - r.T @ r_d
    rates = -gains.attitude_per_s * 0.5 * np.array([error[2, 1], error[0, 2], error[1, 0]])
    thrust_along_body = max(0.0, float(-force @ r[:, 2]))
    return InternalCommand(rates, thrust_norm_for(model, thrust_along_body), r_d, thrust_norm_for(model, thrust))
