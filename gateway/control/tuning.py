"""MPC tunings, their presets, and the checks every tuning passes before it may fly.

A tuning is refused, with the check that failed, by how much and what to change, when
  * Q or P is not symmetric,
  * H = C^T Qbar C + Pbar (eq. 34) is not positive definite (the cost has no minimum), or
  * the nominal sampled-data loop is unstable: the exact zero-order-hold plant at the tuning's
    rate, driven by the first move of the MPC and by whatever offset-free parts the tuning switches
    on (the disturbance observer, the position integral; ``augmented_loop``), has spectral radius
    >= ``max_spectral_radius``.

Presets:
  * ``paper``: Section 5 as printed (N = 5, beta = 0.1, c̄ = 0.01, P = I, the printed Q) with the
    Euler model of Remark 1. The printed Q is indefinite (its position-velocity blocks have
    determinant 150 - 200^2 < 0) and its weights are absolute, so the loop it gives depends on
    the mass: at 16 Hz it is stable only for roughly 0.025-0.15 kg and is refused elsewhere.
  * ``default``: positive definite weights on position, velocity, F/m and u/m, so the closed loop
    is the same for every mass; stable with margin for every shipped vehicle preset; offset-free
    by the disturbance observer (τ = 0.3 s), which learns a mass or thrust-curve error as a scale
    on the thrust, so the bias it feeds the law turns and grows with the thrust (docs/control.md).
    The position integral (``position_integral_per_s2``, the default before, at 2.0) is left off:
    its pole is slow (a time constant of about 4 s).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gateway.control.errors import TuningRejected
from gateway.control.model import DiscreteModel, Discretisation, continuous_model, discretise
from gateway.control.mpc import MpcLaw, build_mpc
from gateway.control.vehicle import VehicleParams
from mhg_geometry.rotations import FloatArray


@dataclass(frozen=True, slots=True, eq=False)
class Tuning:
    """Everything about the controller that is chosen rather than measured.

    q (9x9) weights the state error [zeta_xyz, v_xyz, F_xyz]; p (3x3) weights u - u_d. With
    ``weights_per_unit_mass`` the F and u weights apply to F/m and u/m instead.
    Offset-free tracking (0 for both flies the paper's law as printed): a force bias b joins the
    force state, for the MPC's prediction, Σ and Ω̇_d alike, limited to ``position_integral_limit``
    of the weight, from either or both of
      * ``disturbance_time_constant_s`` τ, the disturbance observer: b̂ from the velocity the model
        predicted against the one measured at each tick, a fading memory of time constant τ
        (after a reset, the plain mean of the innovations until that weighs less). Each
        innovation's share along the thrust moves a thrust scale σ, the rest an additive force:
        b̂ = σ (F − m g e3) + the additive part, at each tick's own thrust vector;
      * ``position_integral_per_s2``: the position error integrated (per unit mass), frozen while
        the thrust or the tilt rate saturates.
    ``max_tilt_rad`` limits the tilt of the constrained variant's plan (``controller =
    "mpc-constrained"``, gateway.control.constraints); the closed form knows no tilt limit.
    """

    name: str
    horizon: int
    rate_hz: float
    beta_per_s: float
    q: FloatArray
    p: FloatArray
    discretisation: Discretisation = Discretisation.ZOH
    weights_per_unit_mass: bool = False
    drag_cbar_override_s_per_m: float | None = None
    yaw_kp_per_s: float = 2.0
    yaw_ki_per_s2: float = 0.2
    yaw_integral_limit_rad_s: float = 0.5
    max_tilt_rate_rad_s: float = 6.0
    max_yaw_rate_rad_s: float = 3.0
    max_tilt_rad: float = 0.7853981633974483  # 45 degrees, PX4's MPC_TILTMAX_AIR default
    thrust_norm_min: float = 0.05
    thrust_norm_max: float = 0.95
    max_spectral_radius: float = 0.999
    position_integral_per_s2: float = 0.0
    position_integral_limit: float = 0.3
    disturbance_time_constant_s: float = 0.0
    sigma_derivative_step_s: float = 1e-4

    @property
    def period_s(self) -> float:
        """The control period, which is also the MPC's model step and the setpoint hold."""
        return 1.0 / self.rate_hz


@dataclass(frozen=True, slots=True)
class TuningReport:
    """What the load-time checks measured."""

    spectral_radius: float
    hessian_min_eigenvalue: float
    q_min_eigenvalue: float


@dataclass(frozen=True, slots=True, eq=False)
class ControlDesign:
    """A vehicle and a tuning that passed the checks, with the model and the gain built from them."""

    vehicle: VehicleParams
    tuning: Tuning
    drag_cbar_s_per_m: float
    model: DiscreteModel
    law: MpcLaw
    report: TuningReport


def _axis_weights(pos: float, vel: float, force: float) -> FloatArray:
    return np.kron(np.diag([pos, vel, force]), np.eye(3)).astype(np.float64)


def paper_tuning() -> Tuning:
    """Section 5 of the paper, exactly as printed, with the Euler model of Remark 1."""
    q = np.eye(9)
    for axis, (pos, cross) in enumerate(((150.0, 200.0), (150.0, 200.0), (1300.0, 500.0))):
        q[axis, axis] = pos
        q[axis, axis + 3] = q[axis + 3, axis] = cross
        q[axis, axis + 6] = q[axis + 6, axis] = 1.0
    return Tuning(
        name="paper",
        horizon=5,
        rate_hz=16.0,
        beta_per_s=0.1,
        q=q,
        p=np.eye(3),
        discretisation=Discretisation.EULER,
        drag_cbar_override_s_per_m=0.01,
    )


def default_tuning(rate_hz: float = 16.0) -> Tuning:
    """Positive definite, mass-normalised weights: the same closed loop for every vehicle."""
    return Tuning(
        name="default",
        horizon=12,
        rate_hz=rate_hz,
        beta_per_s=1.0,
        q=_axis_weights(400.0, 20.0, 0.5),
        p=0.02 * np.eye(3),
        discretisation=Discretisation.ZOH,
        weights_per_unit_mass=True,
        disturbance_time_constant_s=0.3,
    )


PRESETS = {"paper": paper_tuning, "default": default_tuning}


def preset(name: str) -> Tuning:
    """A tuning preset by name (see ``PRESETS``)."""
    try:
        return PRESETS[name]()
    except KeyError:
        raise KeyError(f"unknown tuning preset {name!r}; known: {sorted(PRESETS)}") from None


def augmented_loop(
    plant: DiscreteModel, gain: FloatArray, vehicle: VehicleParams, cbar: float, tuning: Tuning
) -> FloatArray:
    """The sampled closed loop the controller flies, as one matrix: the exact ZOH plant [ζ, v, F],
    the MPC's first move u = -K [ζ, v, F + b] at zero reference, and b's two sources when switched
    on, as the law kernel runs them at the nominal period T:
      * the position integral, b_i(k) = b_i(k-1) + m k_I T ζ(k);
      * the disturbance observer, b̂(k) = b̂(k-1) + (1 - e^(-T/τ)) (m/T) e(k) with the innovation
        e(k) = v(k) - v(k-1) - (T/m) ((F(k-1) + F(k))/2 + b̂(k-1) - m g c̄ (v(k-1) + v(k))/2).
    State: x(k) (9), then b_i(k-1) (3) with the integral, then b̂(k-1), v(k-1), F(k-1) (9) with
    the observer. An unknown constant force only shifts the loop's fixed point, so it is left out."""
    period, mass, g = plant.period_s, vehicle.mass_kg, vehicle.gravity_m_s2
    eye = np.eye(3)
    integral = tuning.position_integral_per_s2 > 0
    observer = tuning.disturbance_time_constant_s > 0
    size = 9 + (3 if integral else 0) + (9 if observer else 0)

    def pick(start: int) -> FloatArray:  # the 3 states at ``start`` of the augmented vector
        out = np.zeros((3, size))
        out[:, start : start + 3] = eye
        return out

    zeta, velocity, force = pick(0), pick(3), pick(6)
    bias = np.zeros((3, size))  # b(k) in terms of z(k)
    rows: list[FloatArray] = []
    if integral:
        b_int = pick(9) + mass * tuning.position_integral_per_s2 * period * zeta
        bias = bias + b_int
        rows.append(b_int)
    if observer:
        at = 12 if integral else 9
        b_hat, v_before, f_before = pick(at), pick(at + 3), pick(at + 6)
        drift = 0.5 * (f_before + force) + b_hat - mass * g * cbar * 0.5 * (v_before + velocity)
        innovation = velocity - v_before - period / mass * drift
        blend = 1.0 - np.exp(-period / tuning.disturbance_time_constant_s)
        b_new = b_hat + blend * mass / period * innovation
        bias = bias + b_new
        rows += [b_new, velocity, force]
    x = np.vstack((zeta, velocity, force))  # x(k) in terms of z(k)
    u = -gain @ (x + np.vstack((np.zeros((6, size)), bias)))  # u = -K [ζ, v, F + b]
    x_next = plant.a @ x + plant.b @ u
    return np.vstack([x_next, *rows])


def _scaled_weights(tuning: Tuning, mass_kg: float) -> tuple[FloatArray, FloatArray]:
    if not tuning.weights_per_unit_mass:
        return tuning.q, tuning.p
    scale = np.concatenate((np.ones(6), np.full(3, 1.0 / mass_kg)))
    return tuning.q * np.outer(scale, scale), tuning.p / mass_kg**2


def _asymmetry(matrix: FloatArray) -> float:
    return float(np.max(np.abs(matrix - matrix.T)) / max(1.0, float(np.max(np.abs(matrix)))))


def design(vehicle: VehicleParams, tuning: Tuning) -> ControlDesign:
    """Build the MPC for this vehicle and tuning, or raise TuningRejected saying why not."""

    def reject(check: str, detail: str, advice: str) -> TuningRejected:
        return TuningRejected(tuning.name, vehicle.name, check, detail, advice)

    if tuning.horizon < 2:
        raise reject("horizon", f"N = {tuning.horizon}", "Use N >= 2: the first input moves x(k+1) only")
    if not tuning.rate_hz > 0:
        raise reject("rate", f"rate_hz = {tuning.rate_hz}", "Use a positive control rate")
    if tuning.q.shape != (9, 9) or tuning.p.shape != (3, 3):
        raise reject("shape", f"Q is {tuning.q.shape}, P is {tuning.p.shape}", "Q must be 9x9 and P 3x3")
    for label, matrix in (("Q", tuning.q), ("P", tuning.p)):
        if not np.all(np.isfinite(matrix)):
            raise reject(f"{label} finite", f"{label} has non-finite entries", f"Give {label} finite numbers")
        asym = _asymmetry(matrix)
        if asym > 1e-12:
            raise reject(
                f"{label} symmetric",
                f"max |{label} - {label}^T| is {asym:.3g} of its largest entry",
                f"Make {label} symmetric: set each [j, i] entry equal to [i, j]",
            )
    cbar = vehicle.drag_cbar_s_per_m if tuning.drag_cbar_override_s_per_m is None else tuning.drag_cbar_override_s_per_m
    q, p = _scaled_weights(tuning, vehicle.mass_kg)
    a, b = continuous_model(vehicle.mass_kg, cbar, tuning.beta_per_s, vehicle.gravity_m_s2)
    model = discretise(a, b, tuning.period_s, tuning.discretisation)
    law = build_mpc(model, q, p, tuning.horizon)
    h_min = float(np.linalg.eigvalsh(law.hessian)[0])
    h_scale = float(np.max(np.abs(law.hessian)))
    if not h_min > 1e-12 * h_scale:
        raise reject(
            "H positive definite",
            f"smallest eigenvalue of H is {h_min:.3g} (largest entry {h_scale:.3g})",
            "Make P positive definite, or Q positive semi-definite, so the cost has a unique minimum",
        )
    plant = (
        model if tuning.discretisation is Discretisation.ZOH else discretise(a, b, tuning.period_s, Discretisation.ZOH)
    )
    if not tuning.position_integral_per_s2 >= 0 or not tuning.disturbance_time_constant_s >= 0:
        raise reject(
            "offset-free gains",
            f"position_integral_per_s2 = {tuning.position_integral_per_s2}, disturbance_time_constant_s = "
            f"{tuning.disturbance_time_constant_s}",
            "Give each a value >= 0 (0 switches it off)",
        )
    closed_loop = augmented_loop(plant, law.feedback_gain, vehicle, cbar, tuning)
    rho = float(np.max(np.abs(np.linalg.eigvals(closed_loop))))
    if not rho < tuning.max_spectral_radius:
        raise reject(
            "nominal closed loop stable",
            f"spectral radius {rho:.4f} >= {tuning.max_spectral_radius} at {tuning.rate_hz:g} Hz with N = "
            f"{tuning.horizon} for m = {vehicle.mass_kg:g} kg",
            "Weigh F and u per unit mass (weights_per_unit_mass = true, as the 'default' preset does), "
            "lengthen the horizon, make Q positive definite, or slow the position integral or the "
            "disturbance observer (a smaller position_integral_per_s2, a longer disturbance_time_constant_s)",
        )
    report = TuningReport(rho, h_min, float(np.linalg.eigvalsh(0.5 * (tuning.q + tuning.q.T))[0]))
    return ControlDesign(vehicle, tuning, cbar, model, law, report)
