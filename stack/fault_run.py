"""One fault case on real processes: the stack with the impairment proxy between vehicle and
gateway, the injection tools a case uses, and the figures measured against the simulator's truth.

    vehicle_sim --UDP--> netfault proxy --UDP--> gateway        (the proxy impairs both ways)
          \\--truth-->  router  <--poses-- mocap                  (Zenoh, loopback)

``FaultRun`` starts router, proxy, vehicle_sim (its own radio emulator ideal unless told),
mocap and an autostarting gateway that flies the paper's mission once (laps = 1, without the
step test: the matrix is about the figure-8) and stays up
(a STOPPED vehicle may be taken back by command). A case's ``act(run)`` is called 3 s into the
figure-8 and injects its fault through the methods here (proxy and emulator control, signals,
restarts, floods, hostile poses and commands). Afterwards ``measure()`` turns the flight logs,
the truth and the gateway's state changes into a ``Figures`` record. Every process is stopped by
its PID.

Clock modes: ``wall`` (times are the host's monotonic seconds, vehicle_sim's sim time in
real-time mode) or ``lockstep`` (vehicle_sim is the clock of proxy, mocap and gateway,
mhg_common/lockstep.py; times are sim seconds, read here from ``sim/clock``, and a busy host
slows the run instead of faking faults). Waits take run-clock seconds, bounded by
``WALL_BOUND`` times as many wall seconds.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import random
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zenoh
from pymavlink.dialects.v20 import common as mav

from gateway.io.flight_log import read_flight_log
from mocap.frames import WorldFrame
from mocap.pose import PoseSample
from mocap.wire import NATIVE_ENCODING, TRUTH_KEY, encode_native, pose_key
from netfault.client import control as proxy_control
from stack.launch import (
    TruthRecorder,
    errors_by_phase,
    free_tcp_port,
    free_udp_ports,
    started,
    truth_frame,
    zenoh_client,
)

VEHICLE = "vehicle1"
FENCE_MIN_NED_M = np.array([-5.0, -5.0, -3.0])
FENCE_MAX_NED_M = np.array([5.0, 5.0, 0.05])  # the gateway's default fence; the floor with 5 cm of contact
LOCKSTEP_PARTICIPANTS = ("netfault", "mocap", "gateway")
LOCKSTEP_STEP_S = 0.01
"""The fault runs' lockstep step. 10 ms, not vehicle_sim's 5 ms default: half the rounds per sim
second (``python -m bench.faults --lockstep --case baseline`` took 47-50 s against 74-92 s at
5 ms on a 2-core host, same hour), while mocap still captures at 200 Hz (two frames a step, the
older superseded in the gateway's latest-wins slot). The price is latency: each UDP or Zenoh hop
costs one step, so the pose-to-vehicle chain is 30 ms instead of 15; docs/reliability.md has the
figures at this step (loss_40_50ms's figure-8 RMS 20.6 mm there, 18.1 at 5 ms before it)."""
WALL_BOUND = 20.0
"""How many wall seconds a run-clock second may take before a wait gives up (a stopped clock)."""
MISSION_REASONS = ("land", "on the ground")
"""Reasons of the mission's own ending (LANDING at its 'land' phase, then LANDED): not a reaction to a fault."""


@dataclass
class StateLog:
    """The gateway's states as its status reports them, stamped on arrival by ``clock`` (run-clock s)."""

    clock: Callable[[], float] = time.monotonic
    changes: list[tuple[float, str, str]] = field(default_factory=list)
    latest: dict[str, Any] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def on_status(self, sample: zenoh.Sample) -> None:
        """Record one status sample (Zenoh thread)."""
        status = json.loads(sample.payload.to_bytes())
        with self.lock:
            self.latest = status
            if not self.changes or self.changes[-1][1] != status["state"]:
                self.changes.append((self.clock(), status["state"], status["reason"]))

    def state(self) -> str:
        """The newest state ('' before the first status)."""
        with self.lock:
            return self.changes[-1][1] if self.changes else ""

    def phase(self) -> str:
        """The newest tick's mission phase ('' if none)."""
        with self.lock:
            return str(self.latest.get("tick", {}).get("phase", ""))

    def after(self, t: float) -> list[tuple[float, str, str]]:
        """State changes after ``t``."""
        with self.lock:
            return [c for c in self.changes if c[0] > t]


@dataclass(frozen=True)
class Figures:
    """What one case measured (times in seconds of its clock mode, distances in metres)."""

    outcome: str
    final_reason: str
    mission_completed: bool
    states_after_fault: list[str]
    reasons_after_fault: list[str]
    detection_s: float | None
    recovery_s: float | None
    max_excursion_m: float | None
    uncontrolled_drift_m: float | None
    figure8_rms_m: float | None
    setpoints_sent: int
    setpoints_lost: int
    left_fence: bool
    down_and_disarmed: bool
    """At the end the vehicle was on the ground (within 5 cm) and disarmed, by truth."""
    crashed: list[str]
    commands: list[dict[str, Any]]
    counters: dict[str, Any]
    clock_mode: str = "wall"


class FaultRun:
    """The stack for one case (see the module docstring); use as a context manager."""

    def __init__(
        self,
        run_dir: Path,
        uplink: dict[str, float] | None = None,
        downlink: dict[str, float] | None = None,
        gateway_extra: str = "",
        sim_extra: str = "",
        seed: int = 1,
        clock_mode: str = "wall",
    ) -> None:
        if clock_mode not in ("wall", "lockstep"):
            raise ValueError(f"clock_mode is 'wall' or 'lockstep', not {clock_mode!r}")
        self.clock_mode = clock_mode
        self._sim_now: float | None = None
        self.dir = run_dir
        self.dir.mkdir(parents=True, exist_ok=True)
        self.endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        self.vehicle_port, self.listen_port, self.gateway_port, self.control_port = free_udp_ports(4)
        self._uplink, self._downlink, self._seed = uplink or {}, downlink or {}, seed
        self._gateway_extra = gateway_extra
        self.truth = TruthRecorder(VEHICLE)
        self.states = StateLog(self.now)
        self.fault_at: float | None = None
        self.fault_end: float | None = None
        self.recovery_command_at: float | None = None
        self.commands: list[dict[str, Any]] = []
        self.processes: dict[str, subprocess.Popen[bytes]] = {}
        self._stack = contextlib.ExitStack()
        self._gateway_runs = 0
        self._sim_runs = 0
        self._write_configs(gateway_extra, sim_extra)
        self.session: zenoh.Session | None = None
        self._publisher: zenoh.Publisher | None = None
        self._relay_offset_ns: int | None = None
        self._latest_truth: Any = None
        self._truth_lock = threading.Lock()

    # -- set-up ---------------------------------------------------------------------------------

    def _write_configs(self, gateway_extra: str, sim_extra: str) -> None:
        zenoh_table = f'[zenoh]\nmode = "client"\nconnect = ["{self.endpoint}"]\n'
        (self.dir / "sim.toml").write_text(
            f'[sim]\nseed = {self._seed}\n{sim_extra}\n[link]\nprofile = "ideal"\n'
            f"[mavlink]\noffboard_port = {self.vehicle_port}\noffboard_remote_port = {self.listen_port}\n"
            f"gcs_link = false\n{zenoh_table}"
        )
        (self.dir / "mocap.toml").write_text(f'{zenoh_table}[[bodies]]\nname = "{VEHICLE}"\n')
        self._gateway_config(autostart=True)

    def _gateway_config(self, autostart: bool) -> None:
        (self.dir / "gateway.toml").write_text(
            f'[vehicle]\nname = "{VEHICLE}"\npreset = "iris"\nsysid = 1\n'
            f"[mavlink]\nlocal_port = {self.gateway_port}\n"
            f'[zenoh]\nmode = "client"\nconnect = ["{self.endpoint}"]\n'
            f"[mission]\nautostart = {str(autostart).lower()}\nexit_when_landed = false\nlaps = 1\nstep_test = false\n"
            f"{self._gateway_extra}\n"
        )

    def __enter__(self) -> FaultRun:
        self.start_router()
        self.session = self._stack.enter_context(zenoh_client(self.endpoint, wait_s=10.0))
        self.session.declare_subscriber(TRUTH_KEY, self._on_truth)
        self.session.declare_subscriber("sim/clock", self._on_clock)
        self.session.declare_subscriber(f"gateway/{VEHICLE}/status", self.states.on_status)
        self._publisher = self.session.declare_publisher(pose_key(VEHICLE), encoding=NATIVE_ENCODING)
        self._start(
            "proxy",
            ["-m", "netfault", "--listen", str(self.listen_port), "--gateway", str(self.gateway_port),
             "--control", str(self.control_port), "--seed", str(self._seed),
             "--uplink", json.dumps(self._uplink), "--downlink", json.dumps(self._downlink),
             *self._lockstep_args("netfault"), *(["--zenoh", self.endpoint] if self.lockstep else [])],
        )  # fmt: skip
        self.start_vehicle()
        self._start("mocap", ["-m", "mocap", "--config", str(self.dir / "mocap.toml"), *self._lockstep_args("mocap")])
        self.start_gateway()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stack.close()

    def _start(self, name: str, args: list[str], log: str | None = None) -> subprocess.Popen[bytes]:
        process = self._stack.enter_context(started(args, self.dir / f"{log or name}.log", stop_timeout_s=15.0))
        self.processes[name] = process
        return process

    def start_router(self) -> None:
        """(Re)start the Zenoh router on the run's endpoint."""
        self._start("router", ["-m", "stack.router", "--listen", self.endpoint])

    def start_vehicle(self) -> None:
        """(Re)start vehicle_sim: a fresh autopilot, on the ground, disarmed."""
        self._sim_runs += 1
        clock = (
            ["--lockstep-clock", ",".join(LOCKSTEP_PARTICIPANTS), "--lockstep-step", str(LOCKSTEP_STEP_S)]
            if self.lockstep
            else []
        )
        args = ["-m", "vehicle_sim", "--config", str(self.dir / "sim.toml"), *clock]
        self._start("sim", args, f"sim_{self._sim_runs}")

    def start_gateway(self, autostart: bool = True) -> None:
        """(Re)start the gateway, logging to gateway_<n>/ (autostart flips in its config)."""
        self._gateway_runs += 1
        self._gateway_config(autostart)
        log_dir = self.dir / f"gateway_{self._gateway_runs}"
        log_dir.mkdir(exist_ok=True)
        args = ["-m", "gateway", "--config", str(self.dir / "gateway.toml"), "--log-dir", str(log_dir)]
        self._start("gateway", [*args, *self._lockstep_args("gateway")], f"gateway_{self._gateway_runs}")

    @property
    def lockstep(self) -> bool:
        """The run is on vehicle_sim's lockstep clock."""
        return self.clock_mode == "lockstep"

    def _lockstep_args(self, name: str) -> list[str]:
        return ["--lockstep", name] if self.lockstep else []

    def _on_clock(self, sample: zenoh.Sample) -> None:
        """The run's own vehicle_sim's step (docs/wire.md): its time is the run's clock."""
        step = json.loads(sample.payload.to_bytes())
        if step["k"] >= 0:
            self._sim_now = float(step["t"])

    def now(self) -> float:
        """The run's clock: sim seconds in lockstep (0 before the first step), else host monotonic."""
        if not self.lockstep:
            return time.monotonic()
        return self._sim_now if self._sim_now is not None else 0.0

    def sleep(self, seconds: float) -> None:
        """Let ``seconds`` of the run's clock pass (at most WALL_BOUND times as many wall seconds)."""
        if not self.lockstep:
            time.sleep(seconds)
            return
        end, wall_end = self.now() + seconds, time.monotonic() + WALL_BOUND * seconds
        while self.now() < end and time.monotonic() < wall_end:
            time.sleep(0.005)

    def _on_truth(self, sample: zenoh.Sample) -> None:
        frame = truth_frame(sample)
        self.truth.on_frame(frame)
        truth = None if frame is None else frame.sample(VEHICLE)
        if truth is None:
            return
        with self._truth_lock:
            self._latest_truth = truth
            offset = self._relay_offset_ns
        if offset is not None and truth.seq % 2 == 0:  # a 100 Hz mocap system on its own clock
            self.publish_pose(truth.position_ned_m, truth.q_wxyz_frd_to_ned, truth.sim_time_ns + offset, truth.seq)

    # -- waiting --------------------------------------------------------------------------------

    def wait_for(self, predicate: Any, timeout_s: float, what: str) -> None:
        """Wait until ``predicate()``; TimeoutError naming ``what`` and the last states if not."""
        wall_deadline, deadline = time.monotonic() + WALL_BOUND * timeout_s, None
        while time.monotonic() < wall_deadline:
            if predicate():
                return
            if deadline is None and self._sim_started():  # lockstep: from the clock's first step
                deadline = self.now() + timeout_s
            if deadline is not None and self.now() >= deadline:
                break
            time.sleep(0.02)
        raise TimeoutError(f"{what} not within {timeout_s:.0f} s; states {self.states.changes[-6:]}")

    def wait_state(self, state: str, timeout_s: float) -> None:
        """Wait until the gateway reports ``state``."""
        self.wait_for(lambda: self.states.state() == state, timeout_s, f"state {state}")

    def wait_figure8(self, into_s: float = 3.0, timeout_s: float = 60.0) -> None:
        """Wait until the figure-8 has been flown for ``into_s``."""
        self.wait_for(lambda: self.states.phase() == "figure8", timeout_s, "the figure-8")
        self.sleep(into_s)

    def wait_mission_end(self, timeout_s: float = 90.0) -> bool:
        """Wait until the gateway reports LANDED, or STOPPED for 5 s or CONNECTED for 15 s (nothing
        more will happen without a command: autostart has given up), or it exits; False if none of
        that within ``timeout_s``."""
        gateway = self.processes["gateway"]
        deadline, wall_deadline = self.now() + timeout_s, time.monotonic() + WALL_BOUND * timeout_s
        while self.now() < deadline and time.monotonic() < wall_deadline and gateway.poll() is None:
            with self.states.lock:
                last = self.states.changes[-1] if self.states.changes else None
            quiet_s = self.now() - last[0] if last is not None else 0.0
            if last is not None and (
                last[1] == "landed"
                or (last[1] == "stopped" and quiet_s > 5.0)
                or (last[1] == "connected" and quiet_s > 15.0)
            ):
                return True
            time.sleep(0.1)
        return gateway.poll() is not None

    # -- injection ------------------------------------------------------------------------------

    def mark_fault(self, duration_s: float = 0.0) -> None:
        """The fault starts now and lasts ``duration_s``."""
        self.fault_at = self.now()
        self.fault_end = self.fault_at + duration_s

    def proxy(self, request: dict[str, Any]) -> dict[str, Any]:
        """A control request to the impairment proxy."""
        return proxy_control(self.control_port, request)

    def emulator(self, change: dict[str, Any]) -> None:
        """Change vehicle_sim's own radio live (sim/<vehicle>/link query)."""
        assert self.session is not None
        replies = list(self.session.get(f"sim/{VEHICLE}/link", payload=json.dumps(change), timeout=5.0))
        if not replies or replies[0].ok is None:
            raise RuntimeError(f"vehicle_sim refused link change {change}: {replies}")

    def signal(self, name: str, sig: signal.Signals) -> None:
        """Send ``sig`` to one of the run's processes."""
        self.processes[name].send_signal(sig)

    def kill(self, name: str) -> None:
        """SIGKILL one process and reap it."""
        process = self.processes[name]
        process.kill()
        process.wait(timeout=10)

    def command(self, name: str, **args: Any) -> dict[str, Any]:
        """An operator command over Zenoh; the gateway's reply (recorded)."""
        assert self.session is not None
        replies = list(
            self.session.get(f"gateway/{VEHICLE}/cmd", payload=json.dumps({"command": name, **args}), timeout=10.0)
        )
        reply: dict[str, Any] = {"command": name, "no_reply": True}
        for r in replies:
            if r.ok is not None:
                reply = {"command": name, **json.loads(r.ok.payload.to_bytes())}
        self.commands.append(reply)
        return reply

    def raw_command(self, payload: bytes) -> bool:
        """A command query with any payload; whether a reply came."""
        assert self.session is not None
        return any(r.ok is not None for r in self.session.get(f"gateway/{VEHICLE}/cmd", payload=payload, timeout=5.0))

    def latest_truth(self) -> Any:
        """The newest truth sample (mocap.wire.TruthSample)."""
        with self._truth_lock:
            return self._latest_truth

    def publish_pose(self, position_ned_m: Any, q_wxyz: Any, capture_ns: int, seq: int) -> None:
        """One pose on the vehicle's mocap key, native form, NED frame."""
        assert self._publisher is not None
        sample = PoseSample(VEHICLE, seq % 2**32, int(capture_ns), np.asarray(position_ned_m, float),
                            np.asarray(q_wxyz, float), WorldFrame.NED)  # fmt: skip
        self._publisher.put(encode_native(sample))

    def publish_raw_pose(self, payload: bytes) -> None:
        """Any bytes on the vehicle's mocap key."""
        assert self._publisher is not None
        self._publisher.put(payload)

    def relay_mocap(self, clock_offset_ns: int) -> None:
        """From now on, poses come from truth on a clock ``clock_offset_ns`` from sim time (the
        mocap process is expected to be stopped by the caller): a mocap system whose clock restarted."""
        with self._truth_lock:
            self._relay_offset_ns = clock_offset_ns

    @contextlib.contextmanager
    def flood(self, rate_hz: float, seed: int = 7) -> Iterator[dict[str, int]]:
        """While inside: ``rate_hz`` hostile datagrams a second of the run's clock at each MAVLink
        port (the gateway's and the vehicle's), from a stranger's socket: random bytes, truncated
        frames, bad CRCs and valid frames from other systems. Yields the count sent per kind.

        Paced on ``now()``: in lockstep, a rate per sim second, so a starved host slows the run
        instead of thinning the flood or letting it starve the stack (which would fake a fault)."""
        stop = threading.Event()
        sent: dict[str, int] = {"random": 0, "truncated": 0, "bad_crc": 0, "other_system": 0}
        frames = _stranger_frames()
        rng = random.Random(seed)

        def run() -> None:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                period, t = 0.01, self.now()
                per_tick = max(1, round(rate_hz * period))
                while not stop.is_set():
                    for _ in range(per_tick):
                        kind = rng.choice(tuple(sent))
                        data = _hostile(kind, frames, rng)
                        for port in (self.gateway_port, self.vehicle_port):
                            s.sendto(data, ("127.0.0.1", port))
                        sent[kind] += 1
                    t += period
                    while not stop.is_set() and self.now() < t:
                        stop.wait(0.002)

        thread = threading.Thread(target=run, name="flood", daemon=True)
        thread.start()
        try:
            yield sent
        finally:
            stop.set()
            thread.join(timeout=5)

    # -- figures --------------------------------------------------------------------------------

    def _sim_started(self) -> bool:
        return not self.lockstep or self._sim_now is not None

    def measure(self) -> Figures:
        """The case's figures from what was recorded (call after the processes are done)."""
        flight: list[dict[str, Any]] = []
        for n in range(1, self._gateway_runs + 1):
            flight += read_flight_log(self.dir / f"gateway_{n}")
        flight.sort(key=lambda row: row["t"])
        fault_at = self.fault_at if self.fault_at is not None else math.inf
        # An impairment on from the start (no injection) disturbs the whole flight.
        excursion_from = self.fault_at if self.fault_at is not None else -math.inf
        after = self.states.after(fault_at)
        reactions = [t for t, _, why in after if why not in MISSION_REASONS]  # not the mission's own landing
        detection = reactions[0] - fault_at if reactions else None
        recovery = None
        if self.recovery_command_at is not None:
            back = [t for t, s, _ in after if t > self.recovery_command_at and s in ("hold", "tracking", "takeoff")]
            recovery = back[0] - self.recovery_command_at if back else None
        excursions = []
        drift = []
        last_reference: list[float] | None = None
        for row in flight:
            if row["t"] < excursion_from:
                last_reference = row["reference"] or last_reference
                continue
            true = self.truth.at(row["t"])
            if true is None:
                continue
            if row["reference"] is not None and row["phase"] != "touchdown":  # it aims below the ground
                last_reference = row["reference"]
                excursions.append(float(np.linalg.norm(true - np.array(row["reference"]))))
            elif last_reference is not None and row["state"] in ("stopped", "connected", "disconnected"):
                drift.append(float(np.linalg.norm(true - np.array(last_reference))))
        errors = errors_by_phase(flight, self.truth).get("figure8", [])
        with self.truth._lock:  # the whole trace, finished: no writer left
            positions = np.array(self.truth.positions) if self.truth.positions else np.zeros((0, 3))
        left_fence = bool(len(positions)) and bool(
            np.any(positions < FENCE_MIN_NED_M) or np.any(positions > FENCE_MAX_NED_M)
        )
        counts = self._proxy_counts()
        uplink = counts.get("uplink", {})
        completed = (
            bool(self.states.changes)
            and self.states.changes[-1][1] == "landed"
            and any(r["phase"] == "touchdown" for r in flight)
        )
        report = self._gateway_report()
        return Figures(
            outcome=self.states.state(),
            final_reason=self.states.changes[-1][2] if self.states.changes else "",
            mission_completed=completed,
            states_after_fault=[s for _, s, _ in after],
            reasons_after_fault=[r for _, _, r in after],
            detection_s=detection,
            recovery_s=recovery,
            max_excursion_m=max(excursions) if excursions else None,
            uncontrolled_drift_m=max(drift) if drift else None,
            figure8_rms_m=float(np.sqrt(np.mean(np.square(errors)))) if errors else None,
            setpoints_sent=int(report.get("link", {}).get("setpoints_sent", 0)),
            setpoints_lost=int(uplink.get("lost", 0) + uplink.get("blackout", 0)),
            left_fence=left_fence,
            down_and_disarmed=bool(len(positions)) and positions[-1][2] > -0.05 and not self.truth.armed,
            crashed=self._tracebacks(),
            commands=self.commands,
            counters={"proxy": counts, "gateway": report},
            clock_mode=self.clock_mode,
        )

    def _proxy_counts(self) -> dict[str, Any]:
        path = self.dir / "proxy.log"
        for line in reversed(path.read_text().splitlines() if path.exists() else []):
            if line.startswith('{"counts"'):
                return dict(json.loads(line)["counts"])
        return {}

    def _gateway_report(self) -> dict[str, Any]:
        totals: dict[str, Any] = {"link": {}, "mocap": {}, "estimator": {}}
        for n in range(1, self._gateway_runs + 1):
            path = self.dir / f"gateway_{n}" / "gateway.json"
            if path.exists():
                counters = json.loads(path.read_text()).get("counters", {})
                for part in ("link", "mocap", "estimator"):
                    for key, value in counters.get(part, {}).items():
                        totals[part][key] = totals[part].get(key, 0) + value
        return totals

    def _tracebacks(self) -> list[str]:
        return sorted(p.name for p in self.dir.glob("*.log") if "Traceback (most recent call last)" in p.read_text())


def _stranger_frames() -> list[bytes]:
    """Valid MAVLink 2 frames from system 42: heartbeats and telemetry of another vehicle and
    another GCS. Not commands or setpoints: on an unsigned link PX4 obeys those from anyone (that
    is what signing is for, docs/security.md), so they would be an attack, not noise."""
    codec = mav.MAVLink(None, srcSystem=42, srcComponent=1)
    messages = [
        codec.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0),
        codec.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, 129, 6 << 16, 4),
        codec.attitude_quaternion_encode(1000, 1.0, 0.0, 0.0, 0.0, 0.1, 0.1, 0.1, [0.0] * 4),
        codec.extended_sys_state_encode(0, 1),
        codec.statustext_encode(4, b"not your vehicle"),
    ]
    return [bytes(m.pack(codec)) for m in messages]


def _hostile(kind: str, frames: list[bytes], rng: random.Random) -> bytes:
    frame = rng.choice(frames)
    if kind == "random":
        return os.urandom(rng.randint(1, 280))
    if kind == "truncated":
        return frame[: rng.randint(1, len(frame) - 1)]
    if kind == "bad_crc":  # claims to be the vehicle (sysid 1), so it reaches the decoder
        forged = bytearray(frame)
        forged[5] = 1
        forged[-1] ^= 0xA5
        return bytes(forged)
    return frame
