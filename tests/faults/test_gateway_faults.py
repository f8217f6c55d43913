"""Gateway faults with real processes: mocap cut mid-flight ends in a level, controlled landing;
SIGTERM lands, then exits."""

from __future__ import annotations

import json
import math
import signal
import struct
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh

from stack.launch import free_tcp_port, free_udp_ports, started, zenoh_client

pytestmark = pytest.mark.slow


def _write_configs(tmp: Path, endpoint: str) -> tuple[Path, Path, Path]:
    offboard, remote = free_udp_ports(2)
    sim = tmp / "sim.toml"
    sim.write_text(
        f"[mavlink]\noffboard_port = {offboard}\noffboard_remote_port = {remote}\ngcs_link = false\n"
        f'[zenoh]\nmode = "client"\nconnect = ["{endpoint}"]\n'
    )
    mocap = tmp / "mocap.toml"
    mocap.write_text(f'[zenoh]\nmode = "client"\nconnect = ["{endpoint}"]\n[[bodies]]\nname = "vehicle1"\n')
    gateway = tmp / "gateway.toml"
    gateway.write_text(
        f'[mavlink]\nlocal_port = {remote}\n[zenoh]\nconnect = ["{endpoint}"]\n[mission]\nautostart = true\n'
    )
    return sim, mocap, gateway


class _Recorder:
    def __init__(self, session: zenoh.Session) -> None:
        self.states: list[tuple[float, str]] = []
        self.reasons: list[str] = []
        self.tilts: list[tuple[float, float, bool]] = []
        self._lock = threading.Lock()
        session.declare_subscriber("gateway/vehicle1/status", self._status)
        session.declare_subscriber("sim/vehicle1/truth", self._truth)

    def _status(self, sample: zenoh.Sample) -> None:
        status = json.loads(sample.payload.to_bytes())
        state = status["state"]
        with self._lock:
            if not self.states or self.states[-1][1] != state:
                self.states.append((time.monotonic(), state))
                self.reasons.append(status["reason"])

    def _truth(self, sample: zenoh.Sample) -> None:
        v = struct.unpack("<BBHIq3d3d4d3dd4d", sample.payload.to_bytes())
        qx, qy = v[12], v[13]
        with self._lock:
            self.tilts.append((time.monotonic(), 2 * math.asin(min(1.0, math.hypot(qx, qy))), bool(v[1] & 2)))

    def state(self) -> str:
        with self._lock:
            return self.states[-1][1] if self.states else ""

    def wait_for(self, state: str, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.state() == state:
                return True
            time.sleep(0.05)
        return False


def _fly(tmp_path: Path, act: Any) -> tuple[_Recorder, Any]:
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    sim, mocap, gateway = _write_configs(tmp_path, endpoint)
    with started(["-m", "stack.router", "--listen", endpoint], tmp_path / "router.log"):
        time.sleep(1.0)
        session = zenoh_client(endpoint)
        try:
            recorder = _Recorder(session)
            with (
                started(["-m", "vehicle_sim", "--config", str(sim)], tmp_path / "sim.log"),
                started(["-m", "mocap", "--config", str(mocap)], tmp_path / "mocap.log") as mocap_process,
                started(["-m", "gateway", "--config", str(gateway)], tmp_path / "gateway.log") as gateway_process,
            ):
                assert recorder.wait_for("tracking", 40.0), (tmp_path / "gateway.log").read_text()
                time.sleep(3.0)
                result = act(recorder, mocap_process, gateway_process)
        finally:
            session.close()
    return recorder, result


def test_mocap_cut_for_two_seconds_ends_in_a_level_controlled_landing(tmp_path: Path) -> None:
    def cut(recorder: _Recorder, mocap: Any, gateway: Any) -> float:
        at = time.monotonic()
        mocap.send_signal(signal.SIGSTOP)  # the mocap system goes silent
        time.sleep(2.0)
        mocap.send_signal(signal.SIGCONT)
        assert recorder.wait_for("landed", 15.0), (tmp_path / "gateway.log").read_text()
        return at

    recorder, cut_at = _fly(tmp_path, cut)
    states = [s for t, s in recorder.states if t > cut_at]
    assert states[:2] == ["descending", "landed"], recorder.reasons
    descent = [tilt for t, tilt, _ in recorder.tilts if t > cut_at]
    assert descent and max(descent) < 0.3, f"tilted {max(descent):.2f} rad: not level"
    assert recorder.tilts[-1][2]  # the simulator reports it landed


def test_sigterm_lands_then_exits(tmp_path: Path) -> None:
    def terminate(recorder: _Recorder, mocap: Any, gateway: Any) -> tuple[int, float]:
        at = time.monotonic()
        gateway.send_signal(signal.SIGTERM)
        code = gateway.wait(timeout=30)
        return code, time.monotonic() - at

    recorder, (code, took) = _fly(tmp_path, terminate)
    assert code == 0 and took < 21.0
    assert [s for _, s in recorder.states][-2:] == ["landing", "landed"]
