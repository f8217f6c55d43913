"""The controller objects: estimate + reference + now in, rate + thrust setpoints out.

``Controller`` flies one vehicle; ``FleetController`` flies B vehicles of one type and tuning
with the same code batched over a leading axis (one matrix product for all MPC solves). Both
are pure: the gateway, the in-process tests and any outside simulator share them. Per tick:
  1. F from (R, v, T) with T the controller's own thrust integrator (eq. 17);
  2. the MPC over the reference previewed on the horizon, with feedforward
     F_d = m a_d + m g c̄ v_d (eq. 18) and u_d = F_d' + beta F_d (from the jerk);
  3. Σ maps the first move u to (W, Ω_x, Ω_y); the yaw PI gives Ω_z; Ω̇_d comes from Σ along
     the predicted motion with u + u' t, u' from the optimal sequence;
  4. T integrates W over the hold (dynamic extension) within the thrust limits: the integrator
     state itself is clamped, so it cannot wind up.
The setpoint's thrust is the mean of that ramp over the hold, since the autopilot holds one value
for the whole period. Nothing here reads a clock: ``now`` is monotonic seconds from the caller.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

import numpy as np

from gateway.control import law_kernel
from gateway.control.cascade import CascadeGains, FleetCascade
from gateway.control.constrained import ConstrainedMoves, QpOutcome
from gateway.control.constraints import Limits
from gateway.control.setpoints import (
    Estimate,
    FleetEstimate,
    FleetSetpoints,
    Setpoint,
    check_fleet_shapes,
    selection,
)
from gateway.control.sigma import SigmaBatch, SigmaSingular
from gateway.control.trajectory import Reference, preview_many
from gateway.control.tuning import ControlDesign, Tuning, design
from gateway.control.vehicle import VehicleParams
from gateway.control.yaw import YawLoop
from mhg_geometry.rotations import BoolArray, FloatArray, IntArray, rotation_from_quaternion


class FleetController:
    """MPC + Σ for ``count`` vehicles sharing one vehicle model and tuning, checked here. With
    ``constrained`` the moves keep the limits of gateway.control.constraints (thrust, the tuning's
    ``max_tilt_rad``, its tilt rate) over the horizon, through the QP of gateway.control.constrained."""

    def __init__(self, vehicle: VehicleParams, tuning: Tuning, count: int, *, constrained: bool = False) -> None:
        if count < 1:
            raise ValueError(f"count must be at least 1, got {count}")
        self._design: ControlDesign = design(vehicle, tuning)
        self._qp = (
            ConstrainedMoves(self._design, Limits.of(self._design, tuning.max_tilt_rad), count) if constrained else None
        )
        self._count = count
        curve = vehicle.thrust_curve
        self._thrust_min_n = curve.thrust_n(tuning.thrust_norm_min)
        self._thrust_max_n = curve.thrust_n(tuning.thrust_norm_max)
        self._yaw = YawLoop(tuning.yaw_kp_per_s, tuning.yaw_ki_per_s2, tuning.yaw_integral_limit_rad_s, count)
        self._steps: FloatArray = np.arange(tuning.horizon, dtype=np.float64) * tuning.period_s
        self._thrust_n = np.full(count, vehicle.hover_thrust_n)
        self._bias_n = np.zeros((count, 3))
        self._observer = np.zeros((count, law_kernel.OBSERVED))
        self._bias_limit_n = tuning.position_integral_limit * vehicle.hover_thrust_n
        self._last_time_s = np.full(count, -np.inf)
        k = np.empty(law_kernel.CONSTANTS)
        k[law_kernel.PERIOD], k[law_kernel.MASS] = tuning.period_s, vehicle.mass_kg
        k[law_kernel.DRAG], k[law_kernel.BETA] = self._design.drag_cbar_s_per_m, tuning.beta_per_s
        k[law_kernel.GRAVITY] = vehicle.gravity_m_s2
        k[law_kernel.THRUST_MIN], k[law_kernel.THRUST_MAX] = self._thrust_min_n, self._thrust_max_n
        k[law_kernel.BIAS_LIMIT] = self._bias_limit_n
        k[law_kernel.BIAS_GAIN] = vehicle.mass_kg * tuning.position_integral_per_s2
        k[law_kernel.MAX_TILT_RATE], k[law_kernel.MAX_YAW_RATE] = tuning.max_tilt_rate_rad_s, tuning.max_yaw_rate_rad_s
        k[law_kernel.YAW_KP], k[law_kernel.YAW_KI] = tuning.yaw_kp_per_s, tuning.yaw_ki_per_s2
        k[law_kernel.YAW_LIMIT] = tuning.yaw_integral_limit_rad_s
        k[law_kernel.SIGMA_STEP] = tuning.sigma_derivative_step_s
        k[law_kernel.MAX_THRUST], k[law_kernel.CURVE_FACTOR] = curve.max_thrust_n, curve.model_factor
        k[law_kernel.OBSERVER_TAU] = tuning.disturbance_time_constant_s
        self._constants = k

    @property
    def design(self) -> ControlDesign:
        """The checked model, gain and check report this controller flies with."""
        return self._design

    @property
    def count(self) -> int:
        """How many vehicles this controller flies."""
        return self._count

    @property
    def period_s(self) -> float:
        """The control period (the tuning's)."""
        return self._design.tuning.period_s

    @property
    def drag_cbar_s_per_m(self) -> float:
        """The lumped drag the model is built with (the tuning may override the vehicle's)."""
        return self._design.drag_cbar_s_per_m

    @property
    def thrust_state_n(self) -> FloatArray:
        """The dynamic-extension integrators T (B,) in newtons (a copy)."""
        return self._thrust_n.copy()

    @property
    def force_bias_n(self) -> FloatArray:
        """The force bias b (B, 3), NED newtons, that makes tracking offset-free: the position
        integral's plus the disturbance observer's b̂ at the last tick's thrust vector (a copy)."""
        weight = np.array([0.0, 0.0, self._design.vehicle.mass_kg * self._design.vehicle.gravity_m_s2])
        thrust_vector = self._observer[:, 6:9] - weight
        b_hat: FloatArray = np.clip(
            self._observer[:, 10:11] * thrust_vector + self._observer[:, :3], -self._bias_limit_n, self._bias_limit_n
        )
        return self._bias_n + b_hat

    @property
    def observer_scale(self) -> FloatArray:
        """The disturbance observer's thrust scale σ (B,): the share of the thrust the vehicle makes
        beyond (or, negative, short of) what the model says (a copy)."""
        return self._observer[:, 10].copy()

    @property
    def observer_additive_n(self) -> FloatArray:
        """The disturbance observer's additive force (B, 3), NED newtons: what σ does not explain (a copy)."""
        return self._observer[:, :3].copy()

    def reset(
        self,
        thrust_n: FloatArray | float | None = None,
        mask: BoolArray | None = None,
        hovering_q_wxyz: FloatArray | None = None,
        thrust_known: bool = True,
    ) -> None:
        """Engage afresh from ``thrust_n`` (default: hover) so control starts without a thrust jump;
        for all vehicles, or those selected by the boolean ``mask`` (B,).

        ``hovering_q_wxyz`` (B, 4): the attitudes at which the vehicles hold ``thrust_n`` at rest.
        The disturbance observer then starts from the force that balances that hover,
        b̂ = -F(T, R), split as its innovations are (the share along the thrust a scale, the rest
        additive). With ``thrust_known`` (an autopilot's own hover thrust, which knows the true
        weight) it starts on its fading memory at once: a mass or thrust-curve error, or a steady
        push, is known before the first tick instead of learnt from the sag it causes. Without it
        (the believed hover thrust: the vehicle's tilt still says where a steady push comes from,
        but not how heavy the vehicle is) the prior only flies the first tick, and the observer
        learns from its first innovation as from zero: the push is not flown into a drift, and a
        mass error is learnt as fast as without a prior. Without an observer the position integral
        starts from that force instead; without either it changes nothing."""
        start = self._design.vehicle.hover_thrust_n if thrust_n is None else thrust_n
        selected = selection(mask, self._count)
        start_n = np.broadcast_to(np.clip(start, self._thrust_min_n, self._thrust_max_n), (self._count,))
        self._thrust_n[selected] = start_n[selected]
        self._last_time_s[selected] = -np.inf
        self._bias_n[selected] = 0.0
        self._observer[selected] = 0.0
        tuning = self._design.tuning
        if hovering_q_wxyz is not None and tuning.disturbance_time_constant_s > 0:
            self._observer[selected] = self._hover_prior(start_n, hovering_q_wxyz, thrust_known)[selected]
        elif hovering_q_wxyz is not None and tuning.position_integral_per_s2 > 0:
            balance, _ = self._hover_balance(start_n, hovering_q_wxyz)
            self._bias_n[selected] = np.clip(balance, -self._bias_limit_n, self._bias_limit_n)[selected]
        self._yaw.reset(selected)
        if self._qp is not None:
            self._qp.reset(selected)

    def _hover_balance(self, thrust_n: FloatArray, q_wxyz: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(b, t) (B, 3) each: the force b = -F that balances a hover at ``thrust_n`` along body z
        of ``q_wxyz`` (F = m g e3 + t, no drag at rest), and that thrust vector t = -T R e3."""
        vehicle = self._design.vehicle
        thrust_vector = -thrust_n[:, None] * rotation_from_quaternion(np.asarray(q_wxyz, dtype=np.float64))[:, :, 2]
        balance = -thrust_vector
        balance[:, 2] -= vehicle.mass_kg * vehicle.gravity_m_s2
        return balance, thrust_vector

    def _hover_prior(self, thrust_n: FloatArray, q_wxyz: FloatArray, thrust_known: bool) -> FloatArray:
        """Observer rows (B, OBSERVED) whose b̂ is ``_hover_balance``'s, split as an innovation is,
        weighing the whole fading memory when ``thrust_known``, else nothing (see ``reset``)."""
        vehicle, tuning = self._design.vehicle, self._design.tuning
        mg = vehicle.mass_kg * vehicle.gravity_m_s2
        balance, thrust_vector = self._hover_balance(thrust_n, q_wxyz)
        along = np.einsum("bi,bi->b", balance, thrust_vector) / np.einsum("bi,bi->b", thrust_vector, thrust_vector)
        scale = np.clip(along, -self._bias_limit_n / mg, self._bias_limit_n / mg)
        rows = np.zeros((self._count, law_kernel.OBSERVED))
        rows[:, :3] = np.clip(balance - scale[:, None] * thrust_vector, -self._bias_limit_n, self._bias_limit_n)
        rows[:, 6:9] = -balance  # the force state F at that hover (what ``force_bias_n`` reads σ at)
        rows[:, 9] = 1.0 / -math.expm1(-tuning.period_s / tuning.disturbance_time_constant_s) if thrust_known else 0.0
        rows[:, 10] = scale
        return rows

    def update(
        self,
        estimate: FleetEstimate,
        references: Sequence[Reference],
        now: float | FloatArray,
        rows: IntArray | None = None,
        reference_s: float | FloatArray | None = None,
    ) -> FleetSetpoints:
        """One control tick at time ``now`` (s; one for all, or one per row) for every vehicle, or
        for the vehicles ``rows`` (distinct), whose estimates and references come in that order.
        ``now`` is the controller's clock, which its integrators and observer step on; the
        references are read at ``reference_s`` (default ``now``; the gateway's mission clock, which
        stands still while a vehicle holds). Singular rows are flagged, not raised. The arithmetic
        after the preview is one compiled loop over the rows (gateway.control.law_kernel), steps
        1-4 of this module's docstring."""
        count = self._count if rows is None else len(rows)
        check_fleet_shapes(estimate, len(references), count)
        q = np.ascontiguousarray(estimate.q_wxyz_body_to_ned, dtype=np.float64)
        position = np.ascontiguousarray(estimate.position_ned_m, dtype=np.float64)
        velocity = np.ascontiguousarray(estimate.velocity_ned_m_s, dtype=np.float64)
        if q.shape != (count, 4):
            raise ValueError(f"expected {count} quaternions, got {q.shape}")
        fault = law_kernel.check_inputs(position, velocity, q)
        if fault == law_kernel.INPUTS_NOT_FINITE:
            raise ValueError(f"estimate is not finite: position {position}, velocity {velocity}")
        if fault == law_kernel.INPUTS_NO_DIRECTION:
            raise ValueError(f"quaternion {q!r} has no direction (squared norms {np.einsum('ij,ij->i', q, q)})")
        picked = np.arange(count, dtype=np.int64) if rows is None else np.ascontiguousarray(rows, dtype=np.int64)
        times = np.empty(count)
        times[:] = now
        read = times if reference_s is None else np.broadcast_to(np.asarray(reference_s, dtype=np.float64), (count,))
        window = preview_many(references, read[:, None] + self._steps)
        rates, rate_accel = np.empty((count, 3)), np.empty((count, 3))
        u, u_dot, force = np.empty((count, 3)), np.empty((count, 3)), np.empty((count, 3))
        thrust_cmd, thrust_norm, saturated = np.empty(count), np.empty(count), np.empty(count, dtype=np.bool_)
        thrust_rate, rates_xy = np.empty(count), np.empty((count, 2))
        singular, drag_factor = np.empty(count, dtype=np.bool_), np.empty(count)
        thrust_before = self._thrust_n[picked]
        window_arrays = (
            np.ascontiguousarray(window.position_ned_m),
            np.ascontiguousarray(window.velocity_ned_m_s),
            np.ascontiguousarray(window.acceleration_ned_m_s2),
            np.ascontiguousarray(window.jerk_ned_m_s3),
        )
        yaw_arrays = (np.ascontiguousarray(window.yaw_rad), np.ascontiguousarray(window.yaw_rate_rad_s))
        state = (self._thrust_n, self._bias_n, self._observer, self._last_time_s)
        outputs = (rates, rate_accel, u, u_dot, force, thrust_cmd, thrust_norm, saturated, thrust_rate)
        outputs_rest = (rates_xy, singular, drag_factor)
        qp: IntArray | None = None
        if self._qp is None:
            law_kernel.mpc_rows(
                picked, position, velocity, q, times, *window_arrays, *yaw_arrays, *state,
                self._yaw.integral_rad_s, self._design.law.gain, self._constants, *outputs, *outputs_rest,
            )  # fmt: skip
        else:  # the same tick in two halves, the QP's moves between them
            z = np.empty((count, self._design.law.gain.shape[1]))
            work = np.empty((count, law_kernel.WORK))
            law_kernel.prepare_rows(
                picked, position, velocity, q, times, *window_arrays, *state, self._constants, z, work
            )
            forces = work[:, law_kernel.WORK_FORCE : law_kernel.WORK_FORCE + 3]
            bias = forces - work[:, law_kernel.WORK_F0 : law_kernel.WORK_F0 + 3]
            moves, qp = self._qp.moves(picked, z, bias)
            limited = qp == QpOutcome.SOLVED
            law_kernel.finish_rows(
                picked, velocity, q, times, *yaw_arrays, np.ascontiguousarray(moves), limited, work, *state,
                self._yaw.integral_rad_s, self._constants, *outputs, *outputs_rest,
            )  # fmt: skip
        return FleetSetpoints(
            time_s=now,
            body_rates_frd_rad_s=rates,
            body_rate_accel_frd_rad_s2=rate_accel,
            thrust_n=thrust_cmd,
            thrust_norm=thrust_norm,
            u_n_s=u,
            u_dot_n_s2=u_dot,
            force_n=force,
            saturated=saturated,
            sigma=SigmaBatch(thrust_rate, rates_xy, singular, thrust_before, drag_factor),
            qp=qp,
        )


CONTROLLER_KINDS = ("mpc", "mpc-constrained", "cascade")
"""The control laws a gateway config may choose (``[control] controller``)."""


class FleetLaw(Protocol):
    """What the gateway needs of a batched control law: the MPC and the cascade both are one."""

    @property
    def count(self) -> int:
        """How many vehicles it flies."""

    @property
    def period_s(self) -> float:
        """The control period (s)."""

    @property
    def drag_cbar_s_per_m(self) -> float:
        """The lumped drag c̄ its force state uses (s/m)."""

    @property
    def thrust_state_n(self) -> FloatArray:
        """The thrust it holds per vehicle (B,), newtons."""

    def reset(
        self,
        thrust_n: FloatArray | float | None = None,
        mask: BoolArray | None = None,
        hovering_q_wxyz: FloatArray | None = None,
        thrust_known: bool = True,
    ) -> None:
        """Engage afresh from ``thrust_n`` (default: hover), for all vehicles or those in ``mask``;
        with ``hovering_q_wxyz`` (B, 4) the vehicles hold that thrust at rest at those attitudes,
        and the offset-free part starts from what balances it, trusted as far as ``thrust_known``
        says the thrust is the vehicle's true hover (not the believed one)."""

    def update(
        self,
        estimate: FleetEstimate,
        references: Sequence[Reference],
        now: float | FloatArray,
        rows: IntArray | None = None,
        reference_s: float | FloatArray | None = None,
    ) -> FleetSetpoints:
        """One tick at ``now`` (s; scalar or per row; the integrators' clock) for every vehicle, or
        for those in ``rows``, with the references read at ``reference_s`` (default ``now``)."""


def fleet_law(kind: str, vehicle: VehicleParams, tuning: Tuning, count: int) -> FleetLaw:
    """The control law ``kind`` (one of CONTROLLER_KINDS) for ``count`` vehicles at the tuning's rate.

    The cascade takes only the rate from the tuning; its gains are PX4's defaults.
    """
    if kind == "mpc":
        return FleetController(vehicle, tuning, count)
    if kind == "mpc-constrained":
        return FleetController(vehicle, tuning, count, constrained=True)
    if kind == "cascade":
        return FleetCascade(vehicle, CascadeGains(rate_hz=tuning.rate_hz), count)
    raise ValueError(f"controller must be one of {', '.join(CONTROLLER_KINDS)}, got {kind!r}")


class Controller:
    """One vehicle: row ``row`` of a ``FleetLaw``; by default its own fleet of one (the MPC unless
    ``kind`` says otherwise). A fleet's vehicles share one law, so a tick of many is one update."""

    def __init__(
        self, vehicle: VehicleParams, tuning: Tuning, kind: str = "mpc", *, law: FleetLaw | None = None, row: int = 0
    ) -> None:
        self.law = law if law is not None else fleet_law(kind, vehicle, tuning, 1)
        if not 0 <= row < self.law.count:
            raise ValueError(f"row {row} outside a law of {self.law.count} vehicles")
        self.row = row
        self._rows = np.array([row])

    @property
    def design(self) -> ControlDesign:
        """The checked model, gain and check report the MPC flies with (TypeError for the cascade)."""
        if not isinstance(self.law, FleetController):
            raise TypeError(f"{type(self.law).__name__} has no MPC design")
        return self.law.design

    @property
    def period_s(self) -> float:
        """The control period (s)."""
        return self.law.period_s

    @property
    def drag_cbar_s_per_m(self) -> float:
        """The lumped drag c̄ its force state uses (s/m)."""
        return self.law.drag_cbar_s_per_m

    @property
    def thrust_state_n(self) -> float:
        """The dynamic-extension integrator T (N)."""
        return float(self.law.thrust_state_n[self.row])

    def reset(
        self, thrust_n: float | None = None, hovering_q_wxyz: FloatArray | None = None, thrust_known: bool = True
    ) -> None:
        """Engage afresh from ``thrust_n`` (default: hover), so control starts without a thrust
        jump; with ``hovering_q_wxyz`` the vehicle holds that thrust at rest at that attitude, the
        vehicle's true hover thrust or, not ``thrust_known``, the believed one (see
        ``FleetController.reset``)."""
        mask = np.zeros(self.law.count, dtype=np.bool_)
        mask[self.row] = True
        q = None if hovering_q_wxyz is None else np.broadcast_to(hovering_q_wxyz, (self.law.count, 4))
        self.law.reset(thrust_n, mask, q, thrust_known)

    def update(
        self, estimate: Estimate, reference: Reference, now: float, reference_s: float | None = None
    ) -> Setpoint | SigmaSingular:
        """One control tick at time ``now`` (s), the reference read at ``reference_s`` (default
        ``now``). A singular Σ state is returned, not raised."""
        fleet = FleetEstimate(
            estimate.position_ned_m[None], estimate.velocity_ned_m_s[None], estimate.q_wxyz_body_to_ned[None]
        )
        return setpoint_of(self.law.update(fleet, (reference,), now, self._rows, reference_s), 0)


def setpoint_of(out: FleetSetpoints, j: int) -> Setpoint | SigmaSingular:
    """Row ``j`` of a fleet update as one vehicle's setpoint, or why its Σ was singular."""
    if out.sigma is not None and out.sigma.singular[j]:
        return out.sigma.singular_reason(j)
    return Setpoint(
        time_s=float(out.time_s) if np.ndim(out.time_s) == 0 else float(out.time_s[j]),  # type: ignore[index]
        body_rates_frd_rad_s=out.body_rates_frd_rad_s[j],
        body_rate_accel_frd_rad_s2=out.body_rate_accel_frd_rad_s2[j],
        thrust_n=float(out.thrust_n[j]),
        thrust_norm=float(out.thrust_norm[j]),
        u_n_s=out.u_n_s[j],
        u_dot_n_s2=out.u_dot_n_s2[j],
        force_n=out.force_n[j],
        saturated=bool(out.saturated[j]),
        qp=None if out.qp is None else QpOutcome(int(out.qp[j])),
    )
