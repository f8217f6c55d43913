"""The libmotioncapture bridge with its real child process: the mock backend, bad driver data, a dead host."""

from __future__ import annotations

import threading
import time

import pytest

from mocap.config import SdkSettings
from mocap.gate import PoseGate
from mocap.io.sdk_bridge import SdkBridge
from mocap.pose import PoseSample

pytest.importorskip("motioncapture", reason="the motioncapture package (libmotioncapture) is not installed")


def _run(bridge: SdkBridge, seconds: float) -> None:
    stop = threading.Event()
    thread = threading.Thread(target=bridge.run, args=(stop,), daemon=True)
    thread.start()
    time.sleep(seconds)
    stop.set()
    thread.join(timeout=10.0)
    assert not thread.is_alive(), "the supervisor did not stop"


def test_mock_system_streams_mapped_bodies_and_filters_bad_ones() -> None:
    bodies = "cf1(1,2,3,1,0,0,0);ghost(0,0,0,1,0,0,0);broken(nan,0,0,1,0,0,0);skewed(0,0,0,2,0,0,0)"
    settings = SdkSettings(options=(("rigid_bodies", bodies), ("frequency", "100")), frame_timeout_s=5.0)
    gate = PoseGate({"cf1": "vehicle1", "broken": "vehicle2", "skewed": "vehicle3"}, "mock")
    received: list[PoseSample] = []
    bridge = SdkBridge("mock", settings, gate, received.extend)
    _run(bridge, 3.0)
    assert len(received) > 20
    assert {s.body for s in received} == {"vehicle1"}
    assert all(s.host_stamped for s in received)
    assert received[0].position_m.tolist() == [1.0, 2.0, 3.0]
    assert [s.seq for s in received] == list(range(len(received)))
    times = [s.capture_time_ns for s in received]
    assert times == sorted(times)
    assert gate.counters["unknown_body"] >= len(received) - 1  # 'ghost' in every frame
    assert gate.counters["non_finite"] >= len(received) - 1
    assert gate.counters["non_unit_quaternion"] >= len(received) - 1
    assert bridge.counters["sdk_connects"] == 1 and bridge.counters["sdk_restarts"] == 0


def test_dead_host_restarts_with_back_off_and_never_publishes() -> None:
    """Vicon's connect to a host with nothing listening hangs (holding the GIL): the worker process is killed."""
    settings = SdkSettings(hostname="127.0.0.1", frame_timeout_s=0.8, backoff_initial_s=0.2, backoff_max_s=0.4)
    received: list[PoseSample] = []
    bridge = SdkBridge("vicon", settings, PoseGate({"cf1": "cf1"}, "vicon"), received.extend)
    _run(bridge, 4.5)
    assert received == []
    assert bridge.counters["sdk_connects"] == 0
    assert bridge.counters["sdk_restarts"] >= 2
    # stopped either while a worker ran or during a back-off wait
    assert bridge.counters["sdk_restarts"] <= bridge.counters["sdk_starts"] <= bridge.counters["sdk_restarts"] + 1
