"""Real mocap systems (Vicon, OptiTrack, Qualisys, VRPN, libmotioncapture's mock) as a pose source.

A supervisor thread owns one SDK child process (sdk_worker.py) at a time. It waits on the pipe
with a timeout (never spinning), turns each frame into PoseSamples for the configured bodies,
passes them through the PoseGate and hands the admitted ones of each frame, together, to
``on_frame`` (which, in the daemon, does ``loop.call_soon_threadsafe``). When the child dies, reports an error, or sends
nothing for ``frame_timeout_s`` (a dead host hangs inside connect), the supervisor kills it,
waits an exponentially growing back-off and starts another.

Timestamps: the Python binding exposes no system timestamp, so each frame is stamped with the
host's monotonic clock when the child received it, and marked ``host_stamped``.
"""

from __future__ import annotations

import logging
import multiprocessing
import threading
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess

import numpy as np

from mocap.config import SdkSettings
from mocap.gate import PoseGate
from mocap.io.sdk_worker import run_worker
from mocap.pose import PoseSample

log = logging.getLogger("mocap.sdk")


@dataclass(slots=True)
class _Child:
    process: BaseProcess
    conn: Connection


class SdkBridge:
    """Supervises the SDK worker; call ``run(stop)`` in a thread of its own."""

    def __init__(
        self, kind: str, settings: SdkSettings, gate: PoseGate, on_frame: Callable[[list[PoseSample]], None]
    ) -> None:
        self._kind = kind
        self._settings = settings
        self._options = {"hostname": settings.hostname, **dict(settings.options)}
        self._gate = gate
        self._on_frame = on_frame
        self._number = -1
        self._context = multiprocessing.get_context("spawn")
        self.counters: Counter[str] = Counter()

    def _start(self) -> _Child:
        parent, child = self._context.Pipe(duplex=False)
        process = self._context.Process(
            target=run_worker, args=(self._kind, self._options, child), name=f"mocap-sdk-{self._kind}", daemon=True
        )
        process.start()
        child.close()
        self.counters["sdk_starts"] += 1
        return _Child(process, parent)

    @staticmethod
    def _stop(child: _Child) -> None:
        child.conn.close()
        if child.process.is_alive():
            child.process.kill()
        child.process.join(timeout=5.0)

    def run(self, stop: threading.Event) -> None:
        """Keep a worker streaming until ``stop`` is set."""
        backoff = self._settings.backoff_initial_s
        where = f"{self._kind} at {self._settings.hostname}"
        while not stop.is_set():
            child = self._start()
            frames_before = self.counters["frames"]
            try:
                reason = self._stream(child, stop)
            finally:
                self._stop(child)
            if stop.is_set():
                return
            if self.counters["frames"] > frames_before:  # it streamed: the next failure starts afresh
                backoff = self._settings.backoff_initial_s
            self.counters["sdk_restarts"] += 1
            log.warning(
                "%s: %s; restarting in %.1f s (restart %d)", where, reason, backoff, self.counters["sdk_restarts"]
            )
            stop.wait(backoff)
            backoff = min(self._settings.backoff_max_s, 2.0 * backoff)

    def _stream(self, child: _Child, stop: threading.Event) -> str:
        """Read from one worker until it fails; returns why it stopped."""
        timeout = self._settings.frame_timeout_s
        connected = False
        while not stop.is_set():
            if not child.conn.poll(timeout):
                return "no frame" + ("" if connected else " and no connection") + f" within {timeout:g} s"
            try:
                message = child.conn.recv()
            except EOFError:
                return f"worker exited (code {child.process.exitcode})"
            if message[0] == "connected":
                connected = True
                self.counters["sdk_connects"] += 1
                log.info("%s at %s: connected", self._kind, self._settings.hostname)
            elif message[0] == "error":
                self.counters["sdk_errors"] += 1
                return str(message[1])
            else:
                self._frame(int(message[1]), message[2])
        return "stopped"

    def _frame(self, host_time_ns: int, bodies: list[tuple[str, tuple[float, ...], tuple[float, ...]]]) -> None:
        """One SDK frame: every admitted body of it, numbered with the frame (so a body's gaps show)."""
        self.counters["frames"] += 1
        self._number = (self._number + 1) % 2**32
        admitted = []
        for source_name, position, rotation in bodies:
            body = self._gate.body_for(source_name)
            if body is None:
                continue
            sample = PoseSample(
                body=body,
                seq=self._number,
                capture_time_ns=host_time_ns,
                position_m=np.array(position, dtype=np.float64),
                q_wxyz=np.array(rotation, dtype=np.float64),
                frame=self._settings.frame,
                host_stamped=True,
            )
            if self._gate.admit(sample):
                admitted.append(sample)
        if admitted:
            self._on_frame(admitted)
