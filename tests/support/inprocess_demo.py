"""`make demo` until the gateway daemon exists: the control core flies the paper's figure-8 in-process.

No Zenoh, no MAVLink, no separate processes yet: the Controller is ticked at 16 Hz on a virtual
clock against the independent reference plant of tests/support/plant.py, with 10% of setpoints
lost as on the paper's radio. Phases: hover at the start point (from 3 cm low), the figure-8
twice, hover. The phase changes are velocity steps (no min-jerk blending yet), so the first ticks
of each phase carry a transient.
Prints a table per phase (RMS and max 3-D error against the plant's true position) and writes
runs/<timestamp>/summary.json (and runs/latest). Exits 0 only if every phase stayed within 5 cm.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gateway.config import shipped_vehicle
from gateway.control.controller import Controller
from gateway.control.rotations import FloatArray
from gateway.control.trajectory import FigureEight, ReferencePoint, ReferenceWindow
from gateway.control.tuning import default_tuning
from tests.support.closed_loop import fly
from tests.support.plant import PlantParams, PlantState, ReferencePlant

HOVER_S = 4.0
LAPS = 2
LOSS = 0.1
MAX_ALLOWED_M = 0.05


@dataclass(frozen=True)
class HoverThenFigureEight:
    """Hold the figure-8's start point, fly it from ``start_s`` for ``laps`` laps, then hold again."""

    figure8: FigureEight
    start_s: float
    laps: int

    @property
    def end_s(self) -> float:
        """When the last lap ends."""
        return self.start_s + self.laps * self.figure8.period_s

    def _hold(self, t: float) -> ReferencePoint:
        return ReferencePoint(self.figure8.sample(self.start_s if t < self.start_s else self.end_s).position_ned_m)

    def sample(self, t: float) -> ReferencePoint:
        """The reference at one instant."""
        return self.figure8.sample(t) if self.start_s <= t < self.end_s else self._hold(t)

    def preview(self, times_s: FloatArray) -> ReferenceWindow:
        """The reference at each time (phases may change inside the horizon)."""
        rows = [self.sample(float(t)) for t in times_s]
        return ReferenceWindow(
            np.array([r.position_ned_m for r in rows]),
            np.array([r.velocity_ned_m_s for r in rows]),
            np.array([r.acceleration_ned_m_s2 for r in rows]),
            np.array([r.jerk_ned_m_s3 for r in rows]),
            np.array([r.yaw_rad for r in rows]),
            np.array([r.yaw_rate_rad_s for r in rows]),
        )


def main() -> int:
    """Fly, print the table, write the summary; 0 if every phase stayed within bounds."""
    print("make demo: the gateway daemon is not built yet, so this flies the control core in-process")
    print("against the reference plant (virtual clock, 16 Hz, 10% setpoint loss).\n")
    vehicle = shipped_vehicle("iris")
    controller = Controller(vehicle, default_tuning())
    reference = HoverThenFigureEight(FigureEight(t0_s=HOVER_S), start_s=HOVER_S, laps=LAPS)
    start = reference.sample(0.0).position_ned_m
    truth = PlantParams(
        vehicle.mass_kg,
        vehicle.drag_cbar_s_per_m,
        0.0,
        vehicle.thrust_curve.max_thrust_n,
        vehicle.thrust_curve.model_factor,
    )
    plant = ReferencePlant(truth, PlantState(start.copy() + np.array([0.0, 0.0, 0.03]), np.zeros(3)), step_s=2e-3)
    duration = reference.end_s + HOVER_S
    wall = time.perf_counter()
    record = fly(controller, plant, reference, duration, drop_fraction=LOSS, seed=1)
    wall = time.perf_counter() - wall

    phases = {"hover": (0.0, HOVER_S)}
    for lap in range(LAPS):
        phases[f"figure8_lap{lap + 1}"] = (
            HOVER_S + lap * reference.figure8.period_s,
            HOVER_S + (lap + 1) * reference.figure8.period_s,
        )
    phases["hover_end"] = (reference.end_s, duration)
    summary: dict[str, object] = {"vehicle": vehicle.name, "tuning": "default", "rate_hz": 16.0, "loss": LOSS}
    table = {}
    print(f"{'phase':<16}{'rms (mm)':>10}{'max (mm)':>10}{'samples':>9}")
    for name, (t0, t1) in phases.items():
        keep = (record.time_s >= t0) & (record.time_s < t1)
        err = np.linalg.norm(record.position_ned_m[keep] - record.reference_ned_m[keep], axis=1)
        row = {"rms_m": float(np.sqrt(np.mean(err**2))), "max_m": float(np.max(err)), "samples": int(keep.sum())}
        table[name] = row
        print(f"{name:<16}{row['rms_m'] * 1e3:>10.2f}{row['max_m'] * 1e3:>10.2f}{row['samples']:>9}")
    completed = all(row["max_m"] <= MAX_ALLOWED_M for row in table.values()) and record.singular == 0
    summary.update(
        phases=table,
        mission_completed=completed,
        setpoints_sent=record.sent + record.dropped,
        setpoints_delivered=record.sent,
        simulated_s=duration,
        wall_s=round(wall, 2),
    )
    runs = Path("runs")
    run_dir = runs / time.strftime("%Y%m%d-%H%M%S")
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    latest = runs / "latest"
    if latest.is_symlink() or latest.exists():
        latest.unlink()
    latest.symlink_to(run_dir.name)
    print(
        f"\nsetpoints delivered {record.sent} of {record.sent + record.dropped}; {duration:.0f} s flown in {wall:.1f} s"
    )
    print(f"mission {'completed' if completed else 'FAILED'}; summary in {run_dir / 'summary.json'}")
    return 0 if completed else 1


if __name__ == "__main__":
    sys.exit(main())
