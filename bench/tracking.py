"""Benchmark tracking quality: the MPC against the PX4-style cascade on the paper's figure-8.

For each link profile (``ideal``; ``paper-16hz`` with 20% loss and 30 ms latency; ``bursty``) and
speed (1x, 4x), both controllers fly the same scenario in one process on a virtual clock
(stack/in_memory.py: vehicle_sim's core, the simulated mocap with its default noise, the gateway
core): take-off, then the figure-8 by command, with the vehicle 10% heavier than the gateway
believes. The error is the true position minus the reference at each control tick, over the
figure-8 laps (lead-in and lead-out excluded). Same seeds for both controllers, so each sees the
same mocap noise and radio losses.

Then one real-process run (``--real``, on by default): router, vehicle_sim, mocap and the gateway
as separate processes flying the paper's mission on the lossy profile, against the same mission
in memory, as a check that the virtual-time loop and the real stack agree.

Each case is flown ``--seeds`` times (default 3), each seed its own radio losses (the mocap noise is
stack/in_memory.py's seed in every run, so the ideal link's runs agree): one realisation of 20% loss
moves the RMS by up to a millimetre at paper-16hz-loss20-30ms (by 4.5 mm while heartbeats and
commands took setpoints' slots), so one run says less than three.

Prints JSON Lines (DESIGN.md section 7):
  rms_m (the median over the seeds), rms_m_spread (the largest minus the smallest), max_m (the
  largest over all)            case <controller>/<profile>/<speed>, e.g. mpc/paper-16hz-loss20-30ms/1x
  rms_5_40s_m                  the same cases at 1x (the median over the seeds): the RMS from 5 s to
                               40 s into the figure-8 (ticks 80-639 at 16 Hz), issue 14's window for
                               the observer, after its first seconds of learning
  ratio_rms_mpc_over_cascade   case <profile>/<speed> (below 1: the MPC tracks better)
  rms_m                        cases check/in-memory and check/real-process (the paper's mission)
  ratio_real_over_in_memory    case check
Run: python bench/tracking.py [--no-real | --check-only] [--laps N] [--seeds N]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from gateway.config import shipped_vehicle
from gateway.control.tuning import default_tuning
from gateway.core import GatewaySettings
from gateway.supervisor import State
from stack.bench_output import emitter
from stack.demo import PLAIN, DemoStack, fly_mission
from stack.in_memory import StackInMemory, stack
from stack.launch import unwind_on_sigterm
from vehicle_sim.config import load_link_profiles
from vehicle_sim.link import LinkProfile
from vehicle_sim.model import preset
from vehicle_sim.sim import SimSettings, Simulation, VehicleSpec

_emit = emitter("tracking", digits=6)

ROOT = Path(__file__).resolve().parent.parent
MASS_ERROR = 1.1
LOSSY = "paper-16hz-loss20-30ms"


def profiles() -> dict[str, tuple[LinkProfile, LinkProfile]]:
    """The three link profiles by case name (uplink, downlink)."""
    ideal = load_link_profiles("ideal", ROOT)
    up, down = load_link_profiles("paper-16hz", ROOT)
    return {
        "ideal": ideal,
        LOSSY: (replace(up, loss=0.2, latency_s=0.03), down),
        "bursty": load_link_profiles("bursty", ROOT),
    }


def _stack(controller: str, link: tuple[LinkProfile, LinkProfile], seed: int, mission_laps: int = 2) -> StackInMemory:
    up, down = link
    model = preset("iris").scaled(mass_scale=MASS_ERROR)
    spec = VehicleSpec("vehicle1", model, np.zeros(3), 1, 14580, ("127.0.0.1", 14540))
    sim = Simulation([spec], SimSettings(uplink=up, downlink=down, seed=seed), 0.0)
    settings = GatewaySettings(
        shipped_vehicle("iris"),
        default_tuning(),
        controller=controller,
        link_latency_s=up.latency_s,
        uplink_rate_hz=up.rate_limit_hz,
        mission_laps=mission_laps,
    )
    return stack(settings, sim)


def fly_figure_eight(
    controller: str, link: tuple[LinkProfile, LinkProfile], speed: float, laps: int, seed: int = 7
) -> np.ndarray:
    """Take off, fly ``laps`` figure-8s at ``speed`` by command; the tick errors over the laps (m)."""
    return _stack(controller, link, seed=seed).figure_eight_errors(laps, speed)


def fly_paper_mission_in_memory(link: tuple[LinkProfile, LinkProfile]) -> np.ndarray:
    """The demo's mission (one lap) in memory: the tick errors over the figure-8 phase (m)."""
    s = _stack("mpc", link, seed=1, mission_laps=1)
    s.run(2.0)
    s.command("start")
    while s.t < 120.0 and s.gateway.supervisor.state not in (State.LANDED, State.STOPPED):
        s.run(1.0)
    return s.errors_by_phase()["figure8"]


def fly_paper_mission_real(directory: Path) -> float:
    """The same mission through real processes on loopback: figure-8 RMS against the sim's truth (m)."""
    sim = directory / "sim.toml"
    sim.write_text(
        (ROOT / "configs" / "sim" / "demo.toml")
        .read_text()
        .replace("loss = 0.1", "loss = 0.2")
        .replace("latency_s = 0.02", "latency_s = 0.03")
        + f"\n[disturbance]\nmass_scale = {MASS_ERROR}\n"
    )
    gateway = directory / "gateway.toml"
    gateway.write_text(
        (ROOT / "configs" / "gateway" / "demo.toml")
        .read_text()
        .replace("link_latency_s = 0.02", "link_latency_s = 0.03")
        .replace("laps = 2", "laps = 1")
    )
    demo = DemoStack(sim, gateway, PLAIN.mocap, PLAIN.endpoint)
    summary = fly_mission(directory / "run", demo, timeout_s=150.0, progress_to=sys.stderr)  # stdout: JSON Lines
    if not summary.get("mission_completed"):
        raise RuntimeError(f"the real-process mission failed: {summary.get('transitions')}")
    return float(summary["phases"]["figure8"]["rms_m"])


def main(argv: list[str] | None = None) -> int:
    """Run every case and print its records."""
    unwind_on_sigterm()
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--no-real", action="store_true", help="skip the real-process check")
    parser.add_argument("--check-only", action="store_true", help="only the real-process check and its in-memory twin")
    parser.add_argument("--laps", type=int, default=2, help="figure-8 laps per case")
    parser.add_argument("--seeds", type=int, default=3, help="runs per case, each its own radio and mocap noise")
    args = parser.parse_args(argv)
    context = {"vehicle": "iris", "mass_error": MASS_ERROR, "rate_hz": 16.0, "laps": args.laps, "seeds": args.seeds}
    seeds = range(7, 7 + args.seeds)
    for speed in () if args.check_only else (1, 4):
        for name, link in profiles().items():
            rms: dict[str, float] = {}
            for controller in ("mpc", "cascade"):
                runs = [fly_figure_eight(controller, link, float(speed), args.laps, seed) for seed in seeds]
                each = [float(np.sqrt(np.mean(errors**2))) for errors in runs]
                case = f"{controller}/{name}/{speed}x"
                rms[controller] = float(np.median(each))
                _emit(case, "rms_m", rms[controller], "m", ticks=int(runs[0].size), **context)
                _emit(case, "rms_m_spread", max(each) - min(each), "m", **context)
                _emit(case, "max_m", float(max(np.max(errors) for errors in runs)), "m", **context)
                if speed == 1:
                    window = [float(np.sqrt(np.mean(errors[5 * 16 : 40 * 16] ** 2))) for errors in runs]
                    _emit(case, "rms_5_40s_m", float(np.median(window)), "m", **context)
            _emit(f"{name}/{speed}x", "ratio_rms_mpc_over_cascade", rms["mpc"] / rms["cascade"], "ratio", **context)
    if not args.no_real:
        link = profiles()[LOSSY]
        in_memory = float(np.sqrt(np.mean(fly_paper_mission_in_memory(link) ** 2)))
        with tempfile.TemporaryDirectory() as directory:
            real = fly_paper_mission_real(Path(directory))
        check = {"vehicle": "iris", "mass_error": MASS_ERROR, "profile": LOSSY, "mission": "paper, 1 lap"}
        _emit("check/in-memory", "rms_m", in_memory, "m", **check)
        _emit("check/real-process", "rms_m", real, "m", **check)
        _emit("check", "ratio_real_over_in_memory", real / in_memory, "ratio", **check)
    return 0


if __name__ == "__main__":
    sys.exit(main())
