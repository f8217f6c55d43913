"""Start and stop the project's processes (the demo, the benchmarks, the system tests): loopback
only, bounded in time, every process stopped by its PID; and a recorder of vehicle_sim's truth."""

from __future__ import annotations

import bisect
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from mhg_common.zenoh_access import ZenohAccess, zenoh_entries
from mocap.errors import PoseDecodeError
from mocap.wire import TruthFrame, decode_truth_frame

ROOT = Path(__file__).resolve().parent.parent


def free_tcp_port() -> int:
    """A TCP port free on 127.0.0.1 right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def unwind_on_sigterm() -> None:
    """Make SIGTERM end this program as an exception does (SystemExit 143), so every ``started``
    process and every stack is stopped by its PID on the way out. Python's default for SIGTERM
    ends the process at once, leaving the router, vehicle_sim, mocap and gateway it started
    running (seen: a benchmark stopped with ``kill`` orphaned a whole fault case). Call it first
    in the ``main`` of anything that starts processes."""

    def unwind(signum: int, frame: object) -> None:
        del frame
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, unwind)


@contextmanager
def started(args: list[str], log_path: Path, stop_timeout_s: float = 10.0) -> Iterator[subprocess.Popen[bytes]]:
    """Run ``python <args>`` from the repo root with output to log_path; SIGTERM it (then SIGKILL) on exit."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"}
    with log_path.open("wb") as log:
        process = subprocess.Popen([sys.executable, *args], cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
        try:
            yield process
        finally:
            if process.poll() is None:
                process.send_signal(signal.SIGTERM)
                try:
                    process.wait(timeout=stop_timeout_s)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait(timeout=5.0)


def free_udp_run(count: int, attempts: int = 50) -> int:
    """The first of ``count`` consecutive UDP ports free on 127.0.0.1 right now (vehicle_sim numbers
    a fleet's ports from a base: vehicle i on base + i)."""
    for _ in range(attempts):
        base = free_udp_ports(1)[0]
        if base + count > 65536:
            continue
        sockets = []
        try:
            for port in range(base, base + count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sockets.append(s)
                s.bind(("127.0.0.1", port))
            return base
        except OSError:
            continue  # one of them is taken: another base
        finally:
            for s in sockets:
                s.close()
    raise OSError(f"no run of {count} free UDP ports found in {attempts} attempts")


def free_udp_ports(count: int) -> list[int]:
    """``count`` distinct UDP ports free on 127.0.0.1 right now."""
    sockets = []
    try:
        for _ in range(count):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            sockets.append(s)
        return [int(s.getsockname()[1]) for s in sockets]
    finally:
        for s in sockets:
            s.close()


def zenoh_client(endpoint: str, wait_s: float = 0.0, access: ZenohAccess | None = None) -> zenoh.Session:
    """A Zenoh session in client mode on one router endpoint, multicast scouting off, with the
    secure profile's credentials if given; retried for up to ``wait_s`` while the router starts."""
    config = zenoh.Config()
    for key, value in zenoh_entries("client", [endpoint], access=access):
        config.insert_json5(key, value)
    deadline = time.monotonic() + wait_s
    while True:
        try:
            return zenoh.open(config)
        except zenoh.ZError:
            if time.monotonic() >= deadline:
                raise
            time.sleep(0.2)


class TruthRecorder:
    """Ground-truth positions of one vehicle from ``sim/truth`` by sim time (the host's monotonic
    clock in real-time mode); subscribe ``on_sample``, or hand it frames decoded once for many
    (``truth_subscriber``). Thread-safe: Zenoh calls it from its own threads."""

    def __init__(self, vehicle: str = "vehicle1") -> None:
        self.vehicle = vehicle
        self.times: list[float] = []
        self.positions: list[tuple[float, float, float]] = []
        self.armed = False
        """The newest sample's armed flag."""
        self._lock = threading.Lock()

    def on_sample(self, sample: zenoh.Sample) -> None:
        """Record this vehicle's row of one sim/truth sample (a payload that is no truth frame is ignored)."""
        self.on_frame(truth_frame(sample))

    def on_frame(self, frame: TruthFrame | None) -> None:
        """Record this vehicle's row of a decoded frame (None, or a frame without it: nothing)."""
        i = None if frame is None else frame.row(self.vehicle)
        if frame is None or i is None:
            return
        x = frame.state[i]
        with self._lock:
            self.times.append(frame.sim_time_ns * 1e-9)
            self.positions.append((float(x[0]), float(x[1]), float(x[2])))
            self.armed = bool(frame.flags[i] & 1)

    def dump(self, path: Path) -> None:
        """Write the truth as JSON Lines {"t": s, "p": [x, y, z]} (what gateway.plot reads)."""
        with self._lock, path.open("w") as f:
            for t, p in zip(self.times, self.positions, strict=True):
                f.write(json.dumps({"t": t, "p": list(p)}) + "\n")

    def between(self, start: float, end: float) -> np.ndarray:
        """The true positions recorded from ``start`` to ``end`` (sim time), an (n, 3) array."""
        with self._lock:
            i, j = bisect.bisect_left(self.times, start), bisect.bisect_right(self.times, end)
            return np.array(self.positions[i:j], dtype=float).reshape(-1, 3)

    def at(self, t: float) -> np.ndarray | None:
        """The true position recorded nearest after ``t`` (within 50 ms), or None."""
        with self._lock:
            i = bisect.bisect_left(self.times, t)
            if not self.times or i >= len(self.times) or abs(self.times[i] - t) > 0.05:
                return None
            return np.array(self.positions[i])


def truth_frame(sample: zenoh.Sample) -> TruthFrame | None:
    """The sample decoded as a sim/truth frame, or None if it is not one."""
    try:
        return decode_truth_frame(sample.payload.to_bytes())
    except PoseDecodeError:
        return None


def truth_subscriber(recorders: Iterable[TruthRecorder]) -> Callable[[zenoh.Sample], None]:
    """A sim/truth callback that decodes each frame once and hands it to every recorder."""
    chosen = list(recorders)

    def on_sample(sample: zenoh.Sample) -> None:
        frame = truth_frame(sample)
        for recorder in chosen:
            recorder.on_frame(frame)

    return on_sample


def errors_by_phase(flight: list[dict[str, Any]], truth: TruthRecorder) -> dict[str, list[float]]:
    """Per mission phase of a gateway flight log (flight.jsonl rows): |true position - reference|
    (m) at each tick with a reference and a truth sample near it."""
    errors: dict[str, list[float]] = {}
    for row in flight:
        if row["reference"] is None:
            continue
        true = truth.at(row["t"])
        if true is not None:
            errors.setdefault(row["phase"], []).append(float(np.linalg.norm(true - np.array(row["reference"]))))
    return errors
