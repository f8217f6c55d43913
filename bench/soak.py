"""Soak the gateway daemon: hours of flight compressed into N minutes, memory and file descriptors watched.

The router, vehicle_sim and the simulated mocap run as processes (the demo's configs on free
ports); the gateway daemon runs in this process (``gateway.io.daemon.run``, the same code as
``mhg-gateway``), so its resident memory, tracemalloc's allocation sites and its open file
descriptors are this process's. Once tracking it flies figure-8 loops on command, one lap after
another, with its flight log on disk; every 10 s it samples RSS and the open fds.

Prints JSON Lines (DESIGN.md section 7):
  rss_slope_mb_per_h      least-squares slope of RSS over the run, after the first minute (goal < 1)
  rss_mb_start, rss_mb_end
  fds_start, fds_end      open file descriptors
  tick_period_ms_p99      99th percentile of the time between control ticks (16 Hz: 62.5 ms)
  latency_ms_p99          pose-to-setpoint latency at the gateway's socket (its histogram)
  ticks                   control ticks logged, with the count per supervisor state (context: states)
  growth_kb               tracemalloc, traced from minute 1: the largest sites still holding memory
                          allocated since then at the end (context: site)
Run: python bench/soak.py [--minutes 10]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import functools
import json
import os
import platform
import tempfile
import time
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np

from gateway.config import load_gateway_config
from gateway.io.daemon import run
from gateway.io.flight_log import read_flight_log
from gateway.io.logs import setup_logging
from gateway.latency import LatencyHistogram
from stack.bench_output import emitter
from stack.demo import PLAIN, on_free_ports
from stack.launch import started, unwind_on_sigterm, zenoh_client

_emit = functools.partial(emitter("soak"), "hover+figure8")

LAP = json.dumps({"command": "trajectory", "name": "figure8", "laps": 1, "speed": 1.0})
SAMPLE_S = 10.0
WARM_UP_S = 60.0


def _rss_mb() -> float:
    pages = int(Path("/proc/self/statm").read_text().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 1e6


def _fds() -> int:
    return len(os.listdir("/proc/self/fd"))


async def _pilot(endpoint: str, minutes: float, samples: list[tuple[float, float, int]], marks: dict[str, Any]) -> None:
    """Wait for tracking, then fly figure-8 laps until the time is up, sampling RSS and fds."""
    session = zenoh_client(endpoint, wait_s=10.0)
    latest: dict[str, Any] = {}
    session.declare_subscriber("gateway/vehicle1/status", lambda s: latest.update(json.loads(s.payload.to_bytes())))
    try:
        while latest.get("state") != "tracking":
            await asyncio.sleep(0.5)
        start = time.monotonic()
        next_sample = start
        lap_sent = 0.0
        while time.monotonic() - start < minutes * 60.0:
            now = time.monotonic()
            phase = (latest.get("tick") or {}).get("phase")
            if phase in ("hover", "hold", "hold_step", "hover_end") and now - lap_sent > 5.0:
                # On a thread: the gateway answers on this very event loop, which must keep running.
                await asyncio.to_thread(lambda: list(session.get("gateway/vehicle1/cmd", payload=LAP, timeout=2.0)))
                lap_sent = now
            if now >= next_sample:
                samples.append((now - start, _rss_mb(), _fds()))
                next_sample += SAMPLE_S
                if "traced" not in marks and now - start >= WARM_UP_S:
                    # Traced from here on, one frame deep (deeper tracing slows the daemon it measures):
                    # what is still allocated at the end was allocated during the soak and kept.
                    tracemalloc.start(1)
                    marks["traced"] = True
            await asyncio.sleep(0.2)
        if tracemalloc.is_tracing():
            marks["end"] = tracemalloc.take_snapshot()
            tracemalloc.stop()
        os.kill(os.getpid(), 2)  # SIGINT: the daemon lands the vehicle and returns
    finally:
        session.close()


async def _soak(run_dir: Path, minutes: float) -> tuple[list[tuple[float, float, int]], dict[str, Any]]:
    demo = on_free_ports(run_dir, PLAIN)
    text = demo.gateway.read_text().replace("exit_when_landed = true", "exit_when_landed = false")
    demo.gateway.write_text(text)
    config = load_gateway_config(demo.gateway)
    samples: list[tuple[float, float, int]] = []
    marks: dict[str, Any] = {}
    with contextlib.ExitStack() as stack:
        stack.enter_context(started(["-m", "stack.router", "--listen", demo.endpoint], run_dir / "router.log"))
        stack.enter_context(started(["-m", "vehicle_sim", "--config", str(demo.sim)], run_dir / "vehicle_sim.log"))
        stack.enter_context(started(["-m", "mocap", "--config", str(demo.mocap)], run_dir / "mocap.log"))
        pilot = asyncio.ensure_future(_pilot(demo.endpoint, minutes, samples, marks))
        await run(config, run_dir / "log")
        await pilot
    return samples, marks


def main(argv: list[str] | None = None) -> int:
    """Run the soak and print its records."""
    unwind_on_sigterm()
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="how long to fly loops (default 10)")
    args = parser.parse_args(argv)
    setup_logging("WARNING", "text")
    context = {"machine": platform.machine(), "cpus": os.cpu_count(), "minutes": args.minutes}
    with tempfile.TemporaryDirectory() as tmp:
        samples, marks = asyncio.run(_soak(Path(tmp), args.minutes))
        rows = read_flight_log(Path(tmp) / "log")
        report = json.loads((Path(tmp) / "log" / "gateway.json").read_text())
    t = np.array([s[0] for s in samples])
    rss = np.array([s[1] for s in samples])
    steady = t >= min(WARM_UP_S, t[-1] / 2)
    slope = float(np.polyfit(t[steady] / 3600.0, rss[steady], 1)[0]) if steady.sum() >= 2 else float("nan")
    _emit("rss_slope_mb_per_h", slope, "MB/h", **context, samples=int(steady.sum()))
    _emit("rss_mb_start", float(rss[0]), "MB", **context)
    _emit("rss_mb_end", float(rss[-1]), "MB", **context)
    _emit("fds_start", float(samples[0][2]), "count", **context)
    _emit("fds_end", float(samples[-1][2]), "count", **context)
    ticks = np.diff([r["t"] for r in rows if r["state"] == "tracking"])
    _emit("tick_period_ms_p99", float(np.percentile(ticks, 99) * 1e3), "ms", **context, ticks=len(ticks) + 1)
    latency = LatencyHistogram.from_json(report["latency"])
    _emit("latency_ms_p99", latency.percentile_s(99) * 1e3, "ms", **context, setpoints=latency.count)
    states = {s: [r["state"] for r in rows].count(s) for s in {r["state"] for r in rows}}
    _emit("ticks", float(len(rows)), "count", **context, states=states)
    if "end" in marks:
        for stat in marks["end"].statistics("lineno")[:5]:
            _emit("growth_kb", stat.size / 1e3, "kB", **context, site=str(stat.traceback[0]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
