"""One vehicle's stack as real processes on free loopback ports, for the fault tests: router,
vehicle_sim, mocap and an autostarting gateway, plus a recorder of states and true tilt."""

from __future__ import annotations

import json
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from mocap.wire import TRUTH_KEY
from stack.launch import free_tcp_port, free_udp_ports, started, truth_frame, zenoh_client


@dataclass(frozen=True)
class StackConfigs:
    """The three config files and the MAVLink ports: the vehicle binds one, the gateway the other."""

    sim: Path
    mocap: Path
    gateway: Path
    vehicle_port: int
    gateway_port: int


def write_configs(
    tmp: Path,
    endpoint: str,
    sim_mavlink: str = "",
    gateway_mavlink: str = "",
    gateway_extra: str = "",
    autostart: bool = True,
) -> StackConfigs:
    """Configs for one vehicle on free ports; extra ``[mavlink]`` lines for each side (e.g. signing),
    extra tables for the gateway (e.g. ``[service]``). The mission is the paper's with one lap of
    the figure-8 and no step test (the shortest whole one; tests/system/test_demo_stack.py flies
    the full one)."""
    offboard, remote = free_udp_ports(2)
    sim = tmp / "sim.toml"
    sim.write_text(
        f"[mavlink]\noffboard_port = {offboard}\noffboard_remote_port = {remote}\ngcs_link = false\n{sim_mavlink}\n"
        f'[zenoh]\nmode = "client"\nconnect = ["{endpoint}"]\n'
    )
    mocap = tmp / "mocap.toml"
    mocap.write_text(f'[zenoh]\nmode = "client"\nconnect = ["{endpoint}"]\n[[bodies]]\nname = "vehicle1"\n')
    gateway = tmp / "gateway.toml"
    gateway.write_text(
        f'[mavlink]\nlocal_port = {remote}\n{gateway_mavlink}\n[zenoh]\nconnect = ["{endpoint}"]\n'
        f"[mission]\nautostart = {str(autostart).lower()}\nlaps = 1\nstep_test = false\n{gateway_extra}\n"
    )
    return StackConfigs(sim, mocap, gateway, offboard, remote)


class Recorder:
    """Gateway states (with reasons) and the vehicle's tilt from truth, as they arrive."""

    def __init__(self, session: zenoh.Session) -> None:
        self.states: list[tuple[float, str]] = []
        self.reasons: list[str] = []
        self.tilts: list[tuple[float, float, bool]] = []
        self._lock = threading.Lock()
        session.declare_subscriber("gateway/vehicle1/status", self._status)
        session.declare_subscriber(TRUTH_KEY, self._truth)

    def _status(self, sample: zenoh.Sample) -> None:
        status = json.loads(sample.payload.to_bytes())
        state = status["state"]
        with self._lock:
            if not self.states or self.states[-1][1] != state:
                self.states.append((time.monotonic(), state))
                self.reasons.append(status["reason"])

    def _truth(self, sample: zenoh.Sample) -> None:
        frame = truth_frame(sample)
        truth = None if frame is None else frame.sample("vehicle1")
        if truth is None:
            return
        qx, qy = truth.q_wxyz_frd_to_ned[1], truth.q_wxyz_frd_to_ned[2]
        with self._lock:
            self.tilts.append((time.monotonic(), 2 * math.asin(min(1.0, math.hypot(qx, qy))), truth.landed))

    def state(self) -> str:
        """The newest state ('' before the first status)."""
        with self._lock:
            return self.states[-1][1] if self.states else ""

    def wait_for(self, state: str, timeout: float) -> bool:
        """Wait until the newest state is ``state``."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.state() == state:
                return True
            time.sleep(0.05)
        return False


def fly(
    tmp_path: Path,
    act: Any,
    sim_mavlink: str = "",
    gateway_mavlink: str = "",
    gateway_extra: str = "",
    gateway_args: tuple[str, ...] = (),
    autostart: bool = True,
) -> tuple[Recorder, Any]:
    """Router, vehicle_sim, mocap and a gateway (autostarting unless told not to); once tracking
    (or connected, without autostart) plus 3 s, ``act(recorder, mocap_process, gateway_process,
    configs)``; every process stopped after."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    configs = write_configs(tmp_path, endpoint, sim_mavlink, gateway_mavlink, gateway_extra, autostart)
    sim, mocap, gateway = configs.sim, configs.mocap, configs.gateway
    with started(["-m", "stack.router", "--listen", endpoint], tmp_path / "router.log"):
        time.sleep(1.0)
        session = zenoh_client(endpoint)
        try:
            recorder = Recorder(session)
            with (
                started(["-m", "vehicle_sim", "--config", str(sim)], tmp_path / "sim.log"),
                started(["-m", "mocap", "--config", str(mocap)], tmp_path / "mocap.log") as mocap_process,
                started(
                    ["-m", "gateway", "--config", str(gateway), *gateway_args], tmp_path / "gateway.log"
                ) as gateway_process,
            ):
                ready = "tracking" if autostart else "connected"
                assert recorder.wait_for(ready, 40.0), (tmp_path / "gateway.log").read_text()
                time.sleep(3.0)
                result = act(recorder, mocap_process, gateway_process, configs)
        finally:
            session.close()
    return recorder, result
