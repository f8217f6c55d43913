"""Benchmark pose-to-setpoint latency end to end: real processes on loopback, link emulation off.

For one vehicle and for N, one gateway process flies hovering vehicles from the simulated mocap at
200 Hz, without its occlusions (stack/fleet.hovering says why). A relay between each vehicle and
the gateway stamps every SET_ATTITUDE_TARGET on arrival; the latency is that arrival time minus
the capture time of the pose the setpoint was computed from (DESIGN.md section 7), all on the
host's monotonic clock. The same figure measured inside the gateway right after ``sendto`` is the
baseline: the difference is what the sockets and the relay add.

Prints JSON Lines (DESIGN.md section 7):
  latency_ms_p50, latency_ms_p99, latency_ms_max   cases n=1 and n=<N>
  at_gateway_socket_ms_p50                          the same, measured in the gateway (baseline)
  in_gateway_ms_p50, in_gateway_ms_p99              from the pose's arrival at the gateway to its
                                                    setpoint leaving the gateway's socket (both
                                                    stamped by the gateway): its own share
  to_gateway_ms_p50, to_gateway_ms_p99              from the capture time to the pose's arrival at
                                                    the gateway: the simulated mocap's own 4-5 ms
                                                    (on purpose) and Zenoh's hop, reported apart
  setpoints_from_stale_pose                         setpoints the timer ran when a pose was
                                                    missing (a dropped frame, a rejected outlier;
                                                    left out of the figures above: they fly an
                                                    older pose)
Each case is flown --runs times (3); each figure is the median of its runs (each record lists
every run's value in ``each_run``).
Run: python bench/latency.py [--fleet N] [--window S] [--runs R]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np

from stack.bench_output import emitter, median_of_runs
from stack.fleet import FleetMeasurement, hover_and_measure
from stack.launch import unwind_on_sigterm

_emit = emitter("latency")


FIGURES = (
    ("latency_ms_p50", "ms"),
    ("latency_ms_p99", "ms"),
    ("latency_ms_max", "ms"),
    ("at_gateway_socket_ms_p50", "ms"),
    ("in_gateway_ms_p50", "ms"),
    ("in_gateway_ms_p99", "ms"),
    ("to_gateway_ms_p50", "ms"),
    ("to_gateway_ms_p99", "ms"),
    ("setpoints_from_stale_pose", "setpoints"),
)


def _figures(m: FleetMeasurement) -> dict[str, float]:
    """One run's figures (FIGURES' names)."""
    ms = np.array(m.latencies_s) * 1e3
    inside = np.array(m.in_gateway_s) * 1e3
    reaching = np.array(m.to_gateway_s) * 1e3
    return {
        "latency_ms_p50": float(np.percentile(ms, 50)),
        "latency_ms_p99": float(np.percentile(ms, 99)),
        "latency_ms_max": float(np.max(ms)),
        "at_gateway_socket_ms_p50": m.at_gateway_socket.percentile_s(50) * 1e3,
        "in_gateway_ms_p50": float(np.percentile(inside, 50)),
        "in_gateway_ms_p99": float(np.percentile(inside, 99)),
        "to_gateway_ms_p50": float(np.percentile(reaching, 50)),
        "to_gateway_ms_p99": float(np.percentile(reaching, 99)),
        "setpoints_from_stale_pose": float(m.from_stale_pose),
        "samples": float(ms.size),
    }


def main(argv: list[str] | None = None) -> int:
    """Measure n=1 and n=N, each ``--runs`` times, and print the medians."""
    unwind_on_sigterm()
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--fleet", type=int, default=4, help="vehicles in the second case")
    parser.add_argument("--window", type=float, default=10.0, help="seconds of hover measured per run")
    parser.add_argument("--runs", type=int, default=3, help="runs per case; each figure is their median")
    args = parser.parse_args(argv)
    context = {
        "mocap_hz": 200.0,
        "rate_hz": 16.0,
        "link": "ideal",
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "runs": args.runs,
    }
    for count in (1, args.fleet):
        runs = []
        for _ in range(args.runs):
            with tempfile.TemporaryDirectory() as directory:
                runs.append(_figures(hover_and_measure(Path(directory), count, args.window)))
        median = median_of_runs(runs)
        case = f"n={count}"
        for metric, unit in FIGURES:
            each = [round(r[metric], 3) for r in runs]
            _emit(case, metric, median[metric], unit, samples=int(median["samples"]), each_run=each, **context)
    return 0


if __name__ == "__main__":
    sys.exit(main())
