"""Fly the control core against the reference plant on a virtual clock (no I/O, no sleeps)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gateway.control.controller import Controller
from gateway.control.setpoints import Estimate, Setpoint
from gateway.control.trajectory import Reference
from gateway.control.vehicle import VehicleParams
from tests.support.plant import Array, PlantParams, ReferencePlant


def plant_for(vehicle: VehicleParams, mass_scale: float = 1.0, rate_feedforward: bool = True) -> PlantParams:
    """The reference plant's truth for what the controller believes ``vehicle`` is, ``mass_scale``
    heavier (no b̄ coupling: the controller's model has none)."""
    return PlantParams(
        mass_kg=vehicle.mass_kg * mass_scale,
        cbar_s_per_m=vehicle.drag_cbar_s_per_m,
        bbar_s_per_m=0.0,
        max_thrust_n=vehicle.thrust_curve.max_thrust_n,
        thrust_model_factor=vehicle.thrust_curve.model_factor,
        use_rate_feedforward=rate_feedforward,
    )


@dataclass
class FlightRecord:
    """Per tick: time, true position, reference position; counts of sent and dropped setpoints."""

    time_s: Array
    position_ned_m: Array
    reference_ned_m: Array
    sent: int
    dropped: int
    singular: int

    def rms_error_m(self, after_s: float = 0.0) -> float:
        """RMS of the 3-D position error over ticks at or after ``after_s``."""
        keep = self.time_s >= after_s
        err = self.position_ned_m[keep] - self.reference_ned_m[keep]
        return float(np.sqrt(np.mean(np.sum(err * err, axis=1))))

    def max_error_m(self, after_s: float = 0.0) -> float:
        """Largest 3-D position error over ticks at or after ``after_s``."""
        keep = self.time_s >= after_s
        return float(np.max(np.linalg.norm(self.position_ned_m[keep] - self.reference_ned_m[keep], axis=1)))


def fly(
    controller: Controller,
    plant: ReferencePlant,
    reference: Reference,
    duration_s: float,
    drop_fraction: float = 0.0,
    seed: int = 0,
) -> FlightRecord:
    """Tick the controller at its rate with the plant's true state; drop setpoints at random."""
    rng = np.random.default_rng(seed)
    period = controller.period_s
    ticks = round(duration_s / period)
    times, positions, refs = np.empty(ticks), np.empty((ticks, 3)), np.empty((ticks, 3))
    sent = dropped = singular = 0
    for k in range(ticks):
        now = plant.time_s
        s = plant.state
        out = controller.update(Estimate(s.position_ned_m, s.velocity_ned_m_s, s.q_wxyz), reference, now)
        times[k], positions[k] = now, s.position_ned_m
        refs[k] = reference.sample(now).position_ned_m
        if not isinstance(out, Setpoint):
            singular += 1
        elif rng.random() < drop_fraction:
            dropped += 1
        else:
            sent += 1
            plant.command(out.body_rates_frd_rad_s, out.body_rate_accel_frd_rad_s2, out.thrust_norm)
        plant.advance(period)
    return FlightRecord(times, positions, refs, sent, dropped, singular)
