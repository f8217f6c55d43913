"""An independent reference plant for closed-loop tests of the control core.

Written apart from gateway/control on purpose (its own quaternion algebra, its own drag term
from eq. 2 and 4 with the coupling b̄), so a shared mistake cannot make both agree. It is the
translational dynamics of eq. 2a with rotor drag, the attitude kinematics, and a first-order
response of the body rates to the commanded rates (optionally with the Ω̇_d feedforward, as the
paper's high-gain loop of eq. 11-12 tracks a ramp). Fixed-step RK4.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
G = 9.80665


def quat_mul(a: Array, b: Array) -> Array:
    """Hamilton product of [w, x, y, z] quaternions."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_rotate(q: Array, v: Array) -> Array:
    """Rotate v (body) into the world frame by the unit quaternion q."""
    qv = np.array([0.0, *v])
    conj = q * np.array([1.0, -1.0, -1.0, -1.0])
    return quat_mul(quat_mul(q, qv), conj)[1:]


@dataclass
class PlantParams:
    """The plant's truth, which the controller may be told differently."""

    mass_kg: float
    cbar_s_per_m: float
    bbar_s_per_m: float
    max_thrust_n: float
    thrust_model_factor: float
    rate_time_constant_s: float = 0.03
    use_rate_feedforward: bool = True


@dataclass
class PlantState:
    """Truth: NED position, velocity, body->NED quaternion, FRD body rates."""

    position_ned_m: Array
    velocity_ned_m_s: Array
    q_wxyz: Array = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    rates_frd_rad_s: Array = field(default_factory=lambda: np.zeros(3))


class ReferencePlant:
    """Integrates the plant under a held (rates, rate accel, normalised thrust) command."""

    def __init__(self, params: PlantParams, state: PlantState, step_s: float = 1e-3) -> None:
        self.params = params
        self.state = state
        self.step_s = step_s
        self.time_s = 0.0
        self._rates_cmd = np.zeros(3)
        self._rate_accel_cmd = np.zeros(3)
        self._cmd_time_s = 0.0
        self._thrust_n = params.mass_kg * G

    def command(self, rates_frd_rad_s: Array, rate_accel_frd_rad_s2: Array, thrust_norm: float) -> None:
        """Latch a new setpoint, held until the next one (what an autopilot does)."""
        self._rates_cmd = np.array(rates_frd_rad_s, dtype=float)
        self._rate_accel_cmd = np.array(rate_accel_frd_rad_s2, dtype=float)
        self._cmd_time_s = self.time_s
        s = min(1.0, max(0.0, thrust_norm))
        f = self.params.thrust_model_factor
        self._thrust_n = self.params.max_thrust_n * ((1 - f) * s + f * s * s)

    def _derivative(self, t: float, x: Array) -> Array:
        p = self.params
        v, q, w = x[3:6], x[6:10], x[10:13]
        thrust = self._thrust_n
        body_v = quat_rotate(q * np.array([1.0, -1.0, -1.0, -1.0]), v)
        kr = np.array([[p.cbar_s_per_m, -p.bbar_s_per_m, 0.0], [p.bbar_s_per_m, p.cbar_s_per_m, 0.0], [0.0, 0.0, 0.0]])
        drag_body = -thrust * kr @ body_v
        accel = np.array([0.0, 0.0, G]) + quat_rotate(q, np.array([0.0, 0.0, -thrust]) + drag_body) / p.mass_kg
        q_dot = 0.5 * quat_mul(q, np.array([0.0, *w]))
        target = self._rates_cmd
        w_dot = np.zeros(3)
        if p.use_rate_feedforward:
            target = target + self._rate_accel_cmd * (t - self._cmd_time_s)
            w_dot = self._rate_accel_cmd.copy()
        w_dot = w_dot + (target - w) / p.rate_time_constant_s
        return np.concatenate((v, accel, q_dot, w_dot))

    def advance(self, duration_s: float) -> None:
        """Integrate for ``duration_s`` with RK4 steps of at most step_s."""
        s = self.state
        x = np.concatenate((s.position_ned_m, s.velocity_ned_m_s, s.q_wxyz, s.rates_frd_rad_s))
        steps = max(1, round(duration_s / self.step_s))
        h = duration_s / steps
        t = self.time_s
        for _ in range(steps):
            k1 = self._derivative(t, x)
            k2 = self._derivative(t + h / 2, x + h / 2 * k1)
            k3 = self._derivative(t + h / 2, x + h / 2 * k2)
            k4 = self._derivative(t + h, x + h * k3)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            x[6:10] /= np.linalg.norm(x[6:10])
            t += h
        self.time_s = t
        self.state = PlantState(x[0:3].copy(), x[3:6].copy(), x[6:10].copy(), x[10:13].copy())
