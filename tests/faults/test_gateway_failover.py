"""A gateway killed mid-flight leaves the vehicle to PX4's failsafe; a restarted one reconnects and
takes control only on command, from a hold, without a thrust jump. Real processes on loopback."""

from __future__ import annotations

import itertools
import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh
from pymavlink import mavutil

from mocap.wire import TRUTH_KEY
from stack.launch import ROOT, free_tcp_port, free_udp_ports, started, truth_frame, zenoh_client

pytestmark = pytest.mark.slow
OFFBOARD = 6 << 16
HOLD = (3 << 24) | (4 << 16)


def _configs(
    tmp: Path, endpoint: str, offboard: int, remote: int, gcs: int, gcs_remote: int
) -> tuple[Path, Path, Path]:
    sim = tmp / "sim.toml"
    sim.write_text(
        f"""
[sim]
seed = 3
[mavlink]
offboard_port = {offboard}
offboard_remote_port = {remote}
gcs_port = {gcs}
gcs_remote_port = {gcs_remote}
[params]
COM_FAIL_ACT_T = 30.0
[zenoh]
mode = "client"
connect = ["{endpoint}"]
"""
    )
    mocap = tmp / "mocap.toml"
    mocap.write_text(f'[zenoh]\nmode = "client"\nconnect = ["{endpoint}"]\n[[bodies]]\nname = "vehicle1"\n')
    gateway = tmp / "gateway.toml"
    gateway.write_text(
        f'[mavlink]\nlocal_port = {remote}\n[zenoh]\nconnect = ["{endpoint}"]\n[mission]\nautostart = true\n'
    )
    return sim, mocap, gateway


class _Watch:
    """Gateway status, vehicle heartbeats (GCS link) and truth thrust, stamped on arrival."""

    def __init__(self, session: zenoh.Session, gcs_port: int) -> None:
        self.status: dict[str, Any] = {}
        self.thrust: list[tuple[float, float]] = []
        self.beats: list[tuple[float, int]] = []
        self._lock = threading.Lock()
        session.declare_subscriber("gateway/vehicle1/status", self._on_status)
        session.declare_subscriber(TRUTH_KEY, self._on_truth)
        self._gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=210, source_component=190)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _on_status(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.status = json.loads(sample.payload.to_bytes())

    def _on_truth(self, sample: zenoh.Sample) -> None:
        frame = truth_frame(sample)
        truth = None if frame is None else frame.sample("vehicle1")
        if truth is None:
            return
        with self._lock:
            self.thrust.append((time.monotonic(), truth.thrust_n))

    def _read(self) -> None:
        self._gcs.mav.heartbeat_send(6, 8, 0, 0, 0)
        while not self._stop.is_set():
            msg = self._gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.1)
            if msg is not None and msg.get_srcSystem() == 1:
                with self._lock:
                    self.beats.append((time.monotonic(), msg.custom_mode))

    def state(self) -> str:
        with self._lock:
            return str(self.status.get("state", ""))

    def wait_for(self, predicate: Any, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(0.05)
        return False

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self._gcs.close()


def test_killed_gateway_leaves_px4_to_its_failsafe_and_a_restarted_one_engages_only_on_command(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    offboard, remote, gcs, gcs_remote = free_udp_ports(4)
    sim_cfg, mocap_cfg, gw_cfg = _configs(tmp_path, endpoint, offboard, remote, gcs, gcs_remote)
    with started(["-m", "stack.router", "--listen", endpoint], tmp_path / "router.log"):
        time.sleep(1.0)
        session = zenoh_client(endpoint)
        watch = _Watch(session, gcs_remote)
        try:
            with (
                started(["-m", "vehicle_sim", "--config", str(sim_cfg)], tmp_path / "sim.log"),
                started(["-m", "mocap", "--config", str(mocap_cfg)], tmp_path / "mocap.log"),
            ):
                with started(["-m", "gateway", "--config", str(gw_cfg)], tmp_path / "gateway_a.log") as first:
                    assert watch.wait_for(lambda: watch.state() == "tracking", 40.0), (
                        tmp_path / "gateway_a.log"
                    ).read_text()
                    time.sleep(3.0)
                    first.send_signal(signal.SIGKILL)
                    killed_at = time.monotonic()
                    first.wait(timeout=5)
                assert watch.wait_for(lambda: any(t > killed_at and m != OFFBOARD for t, m in watch.beats), 5.0)
                left = min(t for t, m in watch.beats if t > killed_at and m != OFFBOARD)
                gw_cfg.write_text(gw_cfg.read_text().replace("autostart = true", "autostart = false"))
                with started(["-m", "gateway", "--config", str(gw_cfg)], tmp_path / "gateway_b.log"):
                    assert watch.wait_for(lambda: watch.state() == "connected", 15.0), (
                        tmp_path / "gateway_b.log"
                    ).read_text()
                    time.sleep(2.0)
                    untouched = [m for t, m in watch.beats if t > time.monotonic() - 1.5]
                    status = subprocess.run(
                        [sys.executable, "-m", "gateway.cli", "status", "--json", "--connect", endpoint],
                        cwd=ROOT, capture_output=True, text=True, timeout=30, check=False,
                    )  # fmt: skip
                    engage_at = time.monotonic()
                    start = subprocess.run(
                        [sys.executable, "-m", "gateway.cli", "start", "--connect", endpoint],
                        cwd=ROOT, capture_output=True, text=True, timeout=30, check=False,
                    )  # fmt: skip
                    assert watch.wait_for(lambda: watch.state() == "hold", 10.0), (
                        tmp_path / "gateway_b.log"
                    ).read_text()
                    time.sleep(2.0)
                    offboard_again = [m for t, m in watch.beats if t > time.monotonic() - 1.5]
        finally:
            watch.close()
            session.close()
    assert 0.8 < left - killed_at < 2.3  # COM_OF_LOSS_T = 1 s, then the next 1 Hz heartbeat
    assert untouched and all(m == HOLD for m in untouched)  # connected, yet commanding nothing
    assert status.returncode == 0 and json.loads(status.stdout)["state"] == "connected", status.stderr
    assert start.returncode == 0 and json.loads(start.stdout)["accepted"] == "start", start.stdout + start.stderr
    assert offboard_again and all(m == OFFBOARD for m in offboard_again)
    around = [f for t, f in watch.thrust if engage_at - 1.0 < t < engage_at + 4.0]
    steps = [abs(b - a) for a, b in itertools.pairwise(around)]
    assert around and max(steps) < 3.0, f"thrust jumped by {max(steps):.2f} N in 5 ms"
    weight = 1.5 * 9.80665
    assert all(0.6 * weight < f < 1.4 * weight for f in around)
