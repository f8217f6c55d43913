"""The gateway as a service, with real processes: how it stops, reloads and leaves its log.

SIGTERM/SIGINT on a vehicle on the ground exits within a second (also with no router to join);
a second SIGINT mid-flight exits at once; SIGHUP applies status_hz and a tighter fence and refuses
the rest without stopping anything; a SIGKILLed gateway leaves its flight log up to its last second.
"""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path
from typing import Any

import pytest

from gateway.io.flight_log import read_flight_log
from stack.launch import ROOT, free_tcp_port, free_udp_ports, started
from tests.support.one_vehicle_stack import Recorder, StackConfigs, fly
from tests.support.waits import wait_for_line

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_gateway_that_cannot_reach_zenoh_stops_within_a_second(tmp_path: Path, signum: int) -> None:
    (port,) = free_udp_ports(1)
    config = tmp_path / "gateway.toml"
    config.write_text(f'[mavlink]\nlocal_port = {port}\n[zenoh]\nconnect = ["tcp/127.0.0.1:{free_tcp_port()}"]\n')
    with started(["-m", "gateway", "--config", str(config)], tmp_path / "gateway.log") as gateway:
        assert wait_for_line(tmp_path / "gateway.log", "cannot join Zenoh", 20.0)
        at = time.monotonic()
        gateway.send_signal(signum)
        code = gateway.wait(timeout=10.0)
        took = time.monotonic() - at
    assert code == 0 and took < 1.0, (took, (tmp_path / "gateway.log").read_text())


def test_sigterm_on_the_ground_exits_within_a_second(tmp_path: Path) -> None:
    def terminate(
        recorder: Recorder, mocap: Any, gateway: subprocess.Popen[bytes], _: StackConfigs
    ) -> tuple[int, float]:
        at = time.monotonic()
        gateway.send_signal(signal.SIGTERM)
        code = gateway.wait(timeout=10.0)
        return code, time.monotonic() - at

    recorder, (code, took) = fly(tmp_path, terminate, autostart=False)
    assert code == 0 and took < 1.0, took
    assert "tracking" not in [s for _, s in recorder.states]


def test_sighup_applies_what_it_may_and_a_second_sigint_stops_at_once(tmp_path: Path) -> None:
    def reload_then_interrupt(
        recorder: Recorder, mocap: Any, gateway: subprocess.Popen[bytes], c: StackConfigs
    ) -> float:
        text = c.gateway.read_text()
        c.gateway.write_text(
            text.replace("[service]\nstatus_hz = 10.0", "[service]\nstatus_hz = 5.0")
            + "[safety]\ngeofence_min_ned_m = [-4.0, -4.0, -2.5]\ngeofence_max_ned_m = [4.0, 4.0, 0.0]\n"
            + "[control]\nrate_hz = 20.0\n"  # not reloadable: refused with a log line
        )
        gateway.send_signal(signal.SIGHUP)
        log = c.gateway.parent / "gateway.log"
        assert wait_for_line(log, "SIGHUP: applied status_hz 5", 5.0), log.read_text()
        assert "vehicle1's fence [-4.0, -4.0, -2.5]..[4.0, 4.0, 0.0]" in log.read_text()
        assert wait_for_line(log, "restart to apply the rest", 1.0)
        time.sleep(1.0)
        assert recorder.state() == "tracking" and gateway.poll() is None  # SIGHUP stopped nothing
        gateway.send_signal(signal.SIGINT)  # the first lands ...
        assert wait_for_line(log, "SIGINT: landing vehicle1", 2.0)
        at = time.monotonic()
        gateway.send_signal(signal.SIGINT)  # ... the second exits now
        gateway.wait(timeout=10.0)
        return time.monotonic() - at

    _, took = fly(tmp_path, reload_then_interrupt, gateway_extra="[service]\nstatus_hz = 10.0\n")
    assert took < 1.0, took


def test_a_sigkilled_gateway_leaves_its_log_up_to_its_last_second(tmp_path: Path) -> None:
    def kill(recorder: Recorder, mocap: Any, gateway: subprocess.Popen[bytes], _: StackConfigs) -> float:
        time.sleep(2.0)
        gateway.kill()
        at = time.monotonic()  # the gateway's loop clock is this host's monotonic clock
        gateway.wait(timeout=5.0)
        return at

    _, killed_at = fly(tmp_path, kill, gateway_args=("--log-dir", str(tmp_path / "log")))
    rows = read_flight_log(tmp_path / "log")
    assert rows and [r["state"] for r in rows].count("tracking") > 16
    assert rows[-1]["t"] >= killed_at - 1.1, (rows[-1]["t"], killed_at)
    assert (tmp_path / "log" / "gateway.json").exists()  # rewritten every 5 s


def _scrape(port: int) -> dict[str, float]:
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=5.0) as response:
        text = response.read().decode()
    samples = {}
    for line in text.splitlines():
        if line and not line.startswith("#"):
            name, value = line.rsplit(" ", 1)
            samples[name] = float(value)
    return samples


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gateway.cli", *args], cwd=ROOT, capture_output=True, text=True, timeout=30, check=False
    )


def test_metrics_status_and_health_of_a_flying_gateway(tmp_path: Path) -> None:
    port = free_tcp_port()

    def look(recorder: Recorder, mocap: Any, gateway: subprocess.Popen[bytes], c: StackConfigs) -> dict[str, float]:
        config = str(c.gateway)
        status = _cli("status", "--config", config)
        assert status.returncode == 0 and status.stdout.startswith("vehicle1: TRACKING"), status.stdout + status.stderr
        assert "mode OFFBOARD" in status.stdout and " armed " in status.stdout
        as_json = _cli("status", "--config", config, "--json")
        assert json.loads(as_json.stdout)["state"] == "tracking"
        assert _cli("health", "--config", config, "--vehicles").returncode == 0
        absent = _cli("health", "--config", config, "--vehicle", "vehicle9", "--vehicles", "--timeout", "1")
        assert absent.returncode == 1 and "vehicle9" in absent.stderr
        return _scrape(port)

    _, metrics = fly(tmp_path, look, gateway_extra=f"[service]\nmetrics_port = {port}\n")
    assert metrics['mhg_gateway_state{state="tracking",vehicle="vehicle1"}'] == 1.0
    assert metrics['mhg_gateway_state{state="connected",vehicle="vehicle1"}'] == 0.0
    assert metrics["mhg_gateway_zenoh_joined"] == 1.0
    assert metrics['mhg_gateway_setpoints_sent_total{vehicle="vehicle1"}'] > 50
    assert metrics['mhg_gateway_pose_to_setpoint_latency_seconds_count{vehicle="vehicle1"}'] > 50
    assert metrics['mhg_gateway_mocap_samples_total{outcome="accepted",vehicle="vehicle1"}'] > 500
    assert metrics['mhg_gateway_ticks_total{vehicle="vehicle1"}'] > 50
    assert 'mhg_gateway_gc_collections_total{generation="2"}' in metrics  # counted from the flight's start
    assert 0.0 <= metrics["mhg_gateway_gc_longest_pause_seconds"] < 1.0


def test_under_systemd_the_gateway_reports_ready_once_joined_and_stopping(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    (port,) = free_udp_ports(1)
    config = tmp_path / "gateway.toml"
    config.write_text(f'[mavlink]\nlocal_port = {port}\n[zenoh]\nconnect = ["{endpoint}"]\n')
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as listener:
        listener.bind(str(tmp_path / "notify"))
        listener.settimeout(20.0)
        monkeypatch.setenv("NOTIFY_SOCKET", str(tmp_path / "notify"))
        monkeypatch.setenv("WATCHDOG_USEC", "1000000")
        with (
            started(["-m", "stack.router", "--listen", endpoint], tmp_path / "router.log"),
            started(["-m", "gateway", "--config", str(config)], tmp_path / "gateway.log") as gateway,
        ):
            assert listener.recv(200).startswith(b"READY=1")
            assert listener.recv(200) == b"WATCHDOG=1"
            gateway.send_signal(signal.SIGTERM)
            while listener.recv(200) != b"STOPPING=1":  # watchdog pings may come first; a timeout fails
                pass
            assert gateway.wait(timeout=5.0) == 0
