"""vehicle_sim as a service, with real processes: it waits for its router with back-off (and stops
on SIGTERM meanwhile), then publishes truth; its metrics endpoint shows the endpoint and the link."""

from __future__ import annotations

import signal
import threading
import time
import urllib.request
from pathlib import Path

import pytest

from stack.launch import free_tcp_port, free_udp_ports, started, zenoh_client
from tests.support.waits import wait_for_line

pytestmark = pytest.mark.slow


def _config(tmp_path: Path, endpoint: str, metrics_port: int = 0) -> Path:
    offboard, remote = free_udp_ports(2)
    path = tmp_path / "sim.toml"
    path.write_text(
        f"[mavlink]\noffboard_port = {offboard}\noffboard_remote_port = {remote}\ngcs_link = false\n"
        f'[zenoh]\nmode = "client"\nconnect = ["{endpoint}"]\n[service]\nmetrics_port = {metrics_port}\n'
    )
    return path


def test_vehicle_sim_waits_for_its_router_then_publishes_truth(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    with started(["-m", "vehicle_sim", "--config", str(_config(tmp_path, endpoint))], tmp_path / "sim.log"):
        assert wait_for_line(tmp_path / "sim.log", "cannot join Zenoh", 20.0), (tmp_path / "sim.log").read_text()
        assert "Traceback" not in (tmp_path / "sim.log").read_text()
        with started(["-m", "stack.router", "--listen", endpoint], tmp_path / "router.log"):
            session = zenoh_client(endpoint, wait_s=10.0)
            try:
                got = threading.Event()
                session.declare_subscriber("sim/truth", lambda _: got.set())
                assert got.wait(20.0), (tmp_path / "sim.log").read_text()
            finally:
                session.close()


def test_vehicle_sim_stops_on_sigterm_while_waiting_for_its_router(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    with started(["-m", "vehicle_sim", "--config", str(_config(tmp_path, endpoint))], tmp_path / "sim.log") as sim:
        assert wait_for_line(tmp_path / "sim.log", "cannot join Zenoh", 20.0)
        at = time.monotonic()
        sim.send_signal(signal.SIGTERM)
        assert sim.wait(timeout=10.0) == 0 and time.monotonic() - at < 1.0


def test_vehicle_sim_metrics_show_the_endpoint_and_the_realtime_lag(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    port = free_tcp_port()
    with (
        started(["-m", "stack.router", "--listen", endpoint], tmp_path / "router.log"),
        started(["-m", "vehicle_sim", "--config", str(_config(tmp_path, endpoint, port))], tmp_path / "sim.log"),
    ):
        deadline = time.monotonic() + 20.0
        text = ""
        while time.monotonic() < deadline and "mhg_sim_endpoint_events_total" not in text:
            time.sleep(0.2)
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=2.0) as response:
                    text = response.read().decode()
            except OSError:
                continue
    sim_log = (tmp_path / "sim.log").read_text()  # what held the sim up, should the first check fail
    assert 'mhg_sim_armed{vehicle="vehicle1"} 0.0' in text, sim_log
    assert "mhg_sim_behind_realtime_seconds" in text and "mhg_sim_behind_realtime_events_total" in text
