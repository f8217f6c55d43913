"""Benchmark where the CPU of a hovering fleet goes: each process of the stack, on this machine.

For each N of ``--vehicles`` (default 1 and 16), the fleet stack (stack/fleet.py: router,
vehicle_sim, mocap at 200 Hz and one gateway process, the harness's latency relays in this
process) takes N vehicles off and hovers; over ``--window`` seconds each process's CPU time is
read from /proc (every thread: Zenoh's own and Python's), so the figure is what that process
costs, not what a sampling profiler attributes. Beside it, in the same run, the time of a fixed
pure-Python loop (10^6 additions), because this shared host's speed swings by 2x within minutes:
compare figures of two runs through that baseline.

Prints JSON Lines (DESIGN.md section 7):
  cpu_pct_of_core          case n=<N>/<process> (router, vehicle_sim, mocap, gateway, harness)
  cpu_pct_of_core          case n=<N>/stack, the sum (200 is both cores full)
  cpu_ms_per_vehicle_second  case n=<N>/<process>, for the gateway, vehicle_sim and mocap
  baseline_ms_python_loop  case host
Run: python bench/stack_cpu.py [--vehicles 1 16] [--window S]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from stack.bench_output import emitter, python_loop_ms
from stack.fleet import cpu_seconds, hovering
from stack.launch import unwind_on_sigterm

_emit = emitter("stack_cpu")


def measure(count: int, window_s: float) -> dict[str, float]:
    """Percent of a core per process over ``window_s`` of hover with ``count`` vehicles."""
    with tempfile.TemporaryDirectory() as directory, hovering(Path(directory), count) as fleet:
        pids = {**fleet.pids, "harness": os.getpid()}
        start_cpu = {name: cpu_seconds(pid) for name, pid in pids.items()}
        start = time.monotonic()
        time.sleep(window_s)
        elapsed = time.monotonic() - start
        return {name: (cpu_seconds(pid) - start_cpu[name]) / elapsed * 100.0 for name, pid in pids.items()}


def main(argv: list[str] | None = None) -> int:
    """Measure each N and print its records."""
    unwind_on_sigterm()
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--vehicles", type=int, nargs="+", default=[1, 16], help="fleet sizes")
    parser.add_argument("--window", type=float, default=10.0, help="seconds of hover measured")
    args = parser.parse_args(argv)
    context = {"mocap_hz": 200.0, "rate_hz": 16.0, "cpus": os.cpu_count(), "window_s": args.window}
    _emit("host", "baseline_ms_python_loop", python_loop_ms(), "ms", **context)
    for count in args.vehicles:
        try:
            shares = measure(count, args.window)
        except RuntimeError as err:
            print(f"stack_cpu: n={count}: {err}", file=sys.stderr)
            continue
        for name, pct in shares.items():
            _emit(f"n={count}/{name}", "cpu_pct_of_core", pct, "%", **context)
            if name in ("gateway", "vehicle_sim", "mocap"):
                _emit(f"n={count}/{name}", "cpu_ms_per_vehicle_second", pct * 10.0 / count, "ms", **context)
        _emit(f"n={count}/stack", "cpu_pct_of_core", sum(shares.values()), "%", **context)
    _emit("host", "baseline_ms_python_loop", python_loop_ms(), "ms", when="after", **context)
    return 0


if __name__ == "__main__":
    sys.exit(main())
