"""Benchmark where the figure-8's millimetres come from: one impairment added at a time.

The paper's figure-8 (2 laps, by command after take-off) flown in memory on a virtual clock
(stack/in_memory.py: vehicle_sim's physics with its rate loop and motors, the simulated mocap, the
gateway's estimator and law), the error being the true position minus the reference at each control
tick over the laps. The first row has perfect mocap (no noise, latency, gaps or outliers), an ideal
link and the true mass; each next row adds one impairment to the previous:

  perfect-mocap   vehicle_sim's rate loop and motors, the estimator on perfect poses
  +latency        the mocap's 4 ms latency and 1 ms jitter
  +position-noise 0.2 mm of position noise (the simulated lab system's)
  +attitude-noise 0.2 degrees of attitude noise
  +gaps           dropouts, occlusions and 3 cm outliers at the simulated system's rates
  +mass-error     the vehicle 10% heavier than the gateway believes
  +radio          the 16 Hz radio's 20% loss and 30 ms latency (bench/tracking.py's lossy case)

(The law alone, on the reference plant with the true state, is tests/integration/test_closed_loop.py:
about 0.5 mm.) Each row is flown four times, so the budget shows what each part buys: with the
defaults (the disturbance observer with its thrust scale, the estimator predicting on the commanded
acceleration with an acceleration noise of 0.1, its 10 ms attitude filter); "constant-velocity",
the estimator's former constant-velocity prediction (acceleration noise 0.3); "integral", the
defaults before the observer (the position integral, 2.0 per s², and that constant-velocity
filter); and "raw-attitude", the pose's attitude unfiltered. Same seeds everywhere.

Then, for the default and the integral, with no disturbance, a 10% mass error, a 10% weaker thrust
curve, or a side push of a tenth of the weight (the lab mocap, an ideal link; the push acting since
before the engagement): the vehicle engaged afresh at hover from the believed hover thrust (as a
take-over is when the autopilot does not say what it holds the vehicle with: ArduPilot, or PX4 in
another gateway's rate OFFBOARD; the observer primed from the measured tilt), and taken over from
PX4's HOLD, whose own position loop knows the true weight, from the thrust it reports; for the side
push also engaged-step, the push starting at the engagement (a step the fresh observer learns while
the vehicle already moves with it): the RMS error over 3-10 s after the engagement, the largest
over 0-10 s, and the overshoot (how far past the point the vehicle went after the largest error of
the first 2 s, along that error's direction).

Prints JSON Lines (DESIGN.md section 7):
  rms_mm, max_mm   case <law>/<row>, law "default", "constant-velocity", "integral" or "raw-attitude"
  rms_3_10s_mm, max_mm, overshoot_mm   case engaged/<law>/<disturbance>, takeover/<law>/<disturbance>
                   and engaged-step/<law>/side
  share_mm         the row's RMS over the previous row's, in quadrature (sqrt(rms² - previous²);
                   0 when the row flew better)
Run: python bench/error_budget.py [--laps N]
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from gateway.config import shipped_vehicle
from gateway.control.tuning import Tuning, default_tuning
from gateway.core import GatewaySettings
from gateway.estimator import EstimatorSettings
from gateway.fleet import GatewayFleet
from mocap.frames import WorldFrame
from mocap.sim_source import SimSourceParams, SimulatedMocap
from stack.bench_output import emitter
from stack.in_memory import StackInMemory
from stack.launch import unwind_on_sigterm
from vehicle_sim.config import load_link_profiles
from vehicle_sim.link import LinkProfile
from vehicle_sim.model import preset
from vehicle_sim.sim import SimSettings, Simulation, VehicleSpec

_emit = emitter("error_budget", digits=3)
ROOT = Path(__file__).resolve().parent.parent

PERFECT = SimSourceParams.perfect()
LAB = SimSourceParams(frame=WorldFrame.Z_UP)


def _rows() -> list[tuple[str, SimSourceParams, float, tuple[LinkProfile, LinkProfile]]]:
    """(row, mocap, mass scale, link), each adding one impairment to the one before."""
    ideal = (LinkProfile(), LinkProfile())
    up, down = load_link_profiles("paper-16hz", ROOT)
    lossy = (replace(up, loss=0.2, latency_s=0.03), down)
    latency = replace(PERFECT, latency_s=LAB.latency_s, jitter_s=LAB.jitter_s)
    position = replace(latency, position_noise_std_m=LAB.position_noise_std_m)
    attitude = replace(position, orientation_noise_std_rad=LAB.orientation_noise_std_rad)
    return [
        ("perfect-mocap", PERFECT, 1.0, ideal),
        ("+latency", latency, 1.0, ideal),
        ("+position-noise", position, 1.0, ideal),
        ("+attitude-noise", attitude, 1.0, ideal),
        ("+gaps", LAB, 1.0, ideal),
        ("+mass-error", LAB, 1.1, ideal),
        ("+radio", LAB, 1.1, lossy),
    ]


def _laws() -> dict[str, tuple[Tuning, EstimatorSettings]]:
    constant_velocity = EstimatorSettings(predict_on_commands=False, accel_noise_m_s2=0.3)
    integral = replace(default_tuning(), disturbance_time_constant_s=0.0, position_integral_per_s2=2.0)
    return {
        "default": (default_tuning(), EstimatorSettings()),
        "constant-velocity": (default_tuning(), constant_velocity),
        "integral": (integral, constant_velocity),
        "raw-attitude": (default_tuning(), EstimatorSettings(attitude_time_constant_s=0.0)),
    }


def _stack(
    mocap: SimSourceParams,
    link: tuple[LinkProfile, LinkProfile],
    tuning: Tuning,
    estimator: EstimatorSettings,
    mass_scale: float = 1.0,
    thrust_scale: float = 1.0,
    pilot: bool = False,
) -> StackInMemory:
    """One iris in memory, ``mass_scale`` heavier and ``thrust_scale`` stronger than believed;
    with ``pilot``, a ground station's link too (to switch it to PX4's HOLD)."""
    up, down = link
    model = preset("iris").scaled(mass_scale=mass_scale, thrust_scale=thrust_scale)
    gcs = (14581, ("127.0.0.1", 14550)) if pilot else (None, None)
    spec = VehicleSpec("vehicle1", model, np.zeros(3), 1, 14580, ("127.0.0.1", 14540), *gcs)
    sim = Simulation([spec], SimSettings(uplink=up, downlink=down, seed=7), 0.0)
    settings = GatewaySettings(
        shipped_vehicle("iris"),
        tuning,
        link_latency_s=up.latency_s,
        uplink_rate_hz=up.rate_limit_hz,
        estimator=estimator,
        mission_step_test=False,
    )
    return StackInMemory(
        sim, GatewayFleet([settings], 0.0), mocap=SimulatedMocap(mocap, ["vehicle1"], np.random.default_rng(3))
    )


DISTURBANCES = {"none": (1.0, 1.0, 0.0), "mass": (1.1, 1.0, 0.0), "thrust": (1.0, 0.9, 0.0), "side": (1.0, 1.0, 0.1)}
"""Engagement cases: (mass scale, thrust scale, side push as a fraction of the weight)."""


def main(argv: list[str] | None = None) -> int:
    """Fly every row with each law, then the engagements, and print their records."""
    unwind_on_sigterm()
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--laps", type=int, default=2, help="figure-8 laps per row")
    args = parser.parse_args(argv)
    context = {"vehicle": "iris", "rate_hz": 16.0, "laps": args.laps, "speed": 1.0}
    for law, (tuning, estimator) in _laws().items():
        previous = 0.0
        for row, mocap, mass_scale, link in _rows():
            errors = _stack(mocap, link, tuning, estimator, mass_scale).figure_eight_errors(args.laps)
            rms = float(np.sqrt(np.mean(errors**2))) * 1e3
            case = f"{law}/{row}"
            _emit(case, "rms_mm", rms, "mm", ticks=int(errors.size), **context)
            _emit(case, "max_mm", float(np.max(errors)) * 1e3, "mm", **context)
            _emit(case, "share_mm", math.sqrt(max(rms**2 - previous**2, 0.0)), "mm", **context)
            previous = rms
    ideal = (LinkProfile(), LinkProfile())
    for law in ("default", "integral"):
        tuning, estimator = _laws()[law]
        for name, (mass_scale, thrust_scale, side) in DISTURBANCES.items():
            for kind in ("engaged", "takeover", "engaged-step") if side else ("engaged", "takeover"):
                s = _stack(LAB, ideal, tuning, estimator, mass_scale, thrust_scale, pilot=kind == "takeover")
                model = s.sim.vehicles[0].spec.model
                push = np.array([side * model.mass_kg * model.gravity_m_s2, 0.0, 0.0]) if side else None
                if kind == "takeover":
                    held = s.taken_over_from_hold(push)
                else:
                    held = s.engaged_at_hover(push, push_at_engagement=kind == "engaged-step")
                case = f"{kind}/{law}/{name}"
                _emit(case, "rms_3_10s_mm", held.rms_3_10s_m * 1e3, "mm", **context)
                _emit(case, "max_mm", held.max_m * 1e3, "mm", **context)
                _emit(case, "overshoot_mm", held.overshoot_m * 1e3, "mm", **context)
    return 0


if __name__ == "__main__":
    sys.exit(main())
