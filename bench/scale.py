"""Benchmark how many vehicles one gateway process flies within budget on this machine.

For N = 1, 2, 4, 8, ..., 64 and 100 (``--max``) one gateway process flies N hovering vehicles
(vehicle_sim and the mocap source in their own processes, mocap at 200 Hz without occlusions,
link emulation off; stack/fleet.hovering says why). N passes if
every vehicle's ticks still send their setpoints at >= 15.9 Hz (of the 16 Hz control rate; the
half-period repeats not counted) and the p99
pose-to-setpoint latency inside the gateway (pose arrival to the setpoint leaving its socket) is
<= 5 ms. The sweep goes on while the rates hold (a latency miss alone does not stop it, so the
figures of larger fleets are printed too) and stops at the first N whose rates fail;
max_vehicles is the largest N that passed both. Each N is flown ``--runs`` times (3), and each
figure is the median of its runs (the pass and the stop are decided on the medians; each record
lists every run's value in ``each_run``, and ``*_spread`` is the largest minus the smallest of
the two budget figures). The end-to-end p99 (from the capture
timestamp, so including the simulated mocap latency, and vehicle_sim's lag where it outgrows that)
is printed beside it. Latencies are of setpoints a pose triggered; those the timer ran while a
body was occluded fly an ever older pose and are counted apart (stack/fleet.FleetMeasurement).
A fleet that does not take off in time ends the sweep; its run directory (the processes' logs) is
kept in runs/scale-n<N>-did-not-fly.

Prints JSON Lines (DESIGN.md section 7):
  min_rate_hz, in_gateway_ms_p99, latency_ms_p99, cpu_ms_per_vehicle_second, passed,
  setpoints_from_stale_pose, baseline_ms_python_loop (the host's speed just before: 10^6
  pure-Python additions; this shared host's speed swings by 2x within minutes),
  in_gateway_ms_p99_spread, cpu_ms_per_vehicle_second_spread                        case n=<N>
  max_vehicles, cpu_ms_per_vehicle_second                                                case sweep
Run: python bench/scale.py [--max N (100)] [--window S] [--runs R]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

from stack.bench_output import emitter, median_of_runs, python_loop_ms
from stack.fleet import FleetMeasurement, hover_and_measure
from stack.launch import unwind_on_sigterm

_emit = emitter("scale")

RATE_HZ = 16.0
MIN_RATE_HZ = 15.9
P99_BUDGET_MS = 5.0


FIGURES = (
    ("min_rate_hz", "Hz"),
    ("in_gateway_ms_p99", "ms"),
    ("latency_ms_p99", "ms"),
    ("cpu_ms_per_vehicle_second", "ms"),
    ("setpoints_from_stale_pose", "setpoints"),
    ("baseline_ms_python_loop", "ms"),
)
SPREAD = ("in_gateway_ms_p99", "cpu_ms_per_vehicle_second")
"""Figures whose spread over the runs (largest minus smallest) is printed beside the median."""


def sweep_sizes(largest: int) -> list[int]:
    """1, 2, 4, ... up to ``largest``, and ``largest`` itself (the issue's 100 is no power of 2)."""
    sizes = [1 << k for k in range(largest.bit_length()) if 1 << k <= largest]
    return sizes if sizes and sizes[-1] == largest else [*sizes, largest]


def _figures(m: FleetMeasurement, count: int, host_ms: float) -> dict[str, float]:
    """One run's figures (FIGURES' names)."""
    return {
        "min_rate_hz": min(m.rates_hz.values()),
        "in_gateway_ms_p99": float(np.percentile(np.array(m.in_gateway_s) * 1e3, 99)),
        "latency_ms_p99": float(np.percentile(np.array(m.latencies_s) * 1e3, 99)),
        "cpu_ms_per_vehicle_second": m.gateway_cpu_s * 1e3 / (count * m.window_s),
        "setpoints_from_stale_pose": float(m.from_stale_pose),
        "baseline_ms_python_loop": host_ms,
    }


def _measured(count: int, runs: int, window_s: float) -> list[dict[str, float]] | None:
    """``runs`` timed hovers of ``count`` vehicles; None if one did not fly (its run is kept)."""
    out = []
    for _ in range(runs):
        host_ms = python_loop_ms()  # the host's speed before this run: compare runs through it
        with tempfile.TemporaryDirectory() as directory:
            try:
                m = hover_and_measure(Path(directory), count, window_s)
            except RuntimeError as err:
                kept = Path("runs") / f"scale-n{count}-did-not-fly"
                shutil.rmtree(kept, ignore_errors=True)
                shutil.copytree(directory, kept)  # its logs say which vehicles did not get up, and why
                print(f"scale: n={count} did not fly: {err}; its run is kept in {kept}", file=sys.stderr)
                return None
        out.append(_figures(m, count, host_ms))
    return out


def main(argv: list[str] | None = None) -> int:
    """Sweep N until the budget breaks; print a record per figure."""
    unwind_on_sigterm()
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--max", type=int, default=100, help="largest N tried (after the powers of 2 below it)")
    parser.add_argument("--window", type=float, default=8.0, help="seconds of hover measured per run")
    parser.add_argument("--runs", type=int, default=3, help="runs per N; each figure is their median")
    args = parser.parse_args(argv)
    context = {
        "mocap_hz": 200.0,
        "rate_hz": RATE_HZ,
        "cpus": os.cpu_count(),
        "budget_p99_ms": P99_BUDGET_MS,
        "runs": args.runs,
    }
    best, best_cpu = 0, float("nan")
    for count in sweep_sizes(args.max):
        runs = _measured(count, args.runs, args.window)
        if runs is None:
            break
        median = median_of_runs(runs)
        rates_hold = median["min_rate_hz"] >= MIN_RATE_HZ
        passed = rates_hold and median["in_gateway_ms_p99"] <= P99_BUDGET_MS
        case = f"n={count}"
        for metric, unit in FIGURES:
            _emit(case, metric, median[metric], unit, each_run=[round(r[metric], 3) for r in runs], **context)
        for metric in SPREAD:
            values = [r[metric] for r in runs]
            _emit(case, f"{metric}_spread", max(values) - min(values), dict(FIGURES)[metric], **context)
        _emit(case, "passed", float(passed), "bool", **context)
        if passed:
            best, best_cpu = count, median["cpu_ms_per_vehicle_second"]
        if not rates_hold:
            break
    _emit("sweep", "max_vehicles", float(best), "vehicles", note="largest N tried that passed", **context)
    _emit("sweep", "cpu_ms_per_vehicle_second", best_cpu, "ms", note="at max_vehicles (median)", **context)
    return 0


if __name__ == "__main__":
    sys.exit(main())
