"""Benchmark pose-to-setpoint latency end to end: real processes on loopback, link emulation off.

For one vehicle and for N, one gateway process flies hovering vehicles from the simulated mocap at
200 Hz (stack/fleet.py). A relay between each vehicle and the gateway stamps every
SET_ATTITUDE_TARGET on arrival; the latency is that arrival time minus the capture time of the pose
the setpoint was computed from (DESIGN.md section 7), all on the host's monotonic clock. The same
figure measured inside the gateway right after ``sendto`` is the baseline: the difference is what
the sockets and the relay add.

Prints JSON Lines (DESIGN.md section 7):
  latency_ms_p50, latency_ms_p99, latency_ms_max   cases n=1 and n=<N>
  at_gateway_socket_ms_p50                          the same, measured in the gateway (baseline)
  in_gateway_ms_p50, in_gateway_ms_p99              from the pose's arrival at the gateway to its
                                                    setpoint leaving the gateway's socket (both
                                                    stamped by the gateway): its own share
  setpoints_from_stale_pose                         setpoints the timer ran while a body was
                                                    occluded (left out of the figures above: they
                                                    fly an ever older pose)
Run: python bench/latency.py [--fleet N] [--window S]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np

from stack.bench_output import emitter
from stack.fleet import hover_and_measure
from stack.launch import unwind_on_sigterm

_emit = emitter("latency")


def main(argv: list[str] | None = None) -> int:
    """Measure n=1 and n=N and print their records."""
    unwind_on_sigterm()
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--fleet", type=int, default=4, help="vehicles in the second case")
    parser.add_argument("--window", type=float, default=10.0, help="seconds of hover measured per case")
    args = parser.parse_args(argv)
    context = {
        "mocap_hz": 200.0,
        "rate_hz": 16.0,
        "link": "ideal",
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
    }
    for count in (1, args.fleet):
        with tempfile.TemporaryDirectory() as directory:
            m = hover_and_measure(Path(directory), count, args.window)
        ms = np.array(m.latencies_s) * 1e3
        case = f"n={count}"
        extra = {"samples": int(ms.size), **context}
        _emit(case, "latency_ms_p50", float(np.percentile(ms, 50)), "ms", **extra)
        _emit(case, "latency_ms_p99", float(np.percentile(ms, 99)), "ms", **extra)
        _emit(case, "latency_ms_max", float(np.max(ms)), "ms", **extra)
        baseline = m.at_gateway_socket.percentile_s(50) * 1e3
        _emit(case, "at_gateway_socket_ms_p50", baseline, "ms", **extra)
        inside = np.array(m.in_gateway_s) * 1e3
        _emit(case, "in_gateway_ms_p50", float(np.percentile(inside, 50)), "ms", **extra)
        _emit(case, "in_gateway_ms_p99", float(np.percentile(inside, 99)), "ms", **extra)
        _emit(case, "setpoints_from_stale_pose", float(m.from_stale_pose), "setpoints", **extra)
    return 0


if __name__ == "__main__":
    sys.exit(main())
