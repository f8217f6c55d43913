"""vehicle_sim on Zenoh: truth at >= 200 Hz in the documented layout, mocap sampling it, a live link change.

Router, vehicle_sim and the simulated mocap source run as separate processes on loopback.
"""

from __future__ import annotations

import itertools
import json
import threading
import time
from pathlib import Path

import pytest
import zenoh
from pymavlink import mavutil

from mocap.frame_wire import decode_frame
from mocap.wire import decode_truth_frame
from stack.launch import free_tcp_port, free_udp_ports, started, zenoh_client

pytestmark = pytest.mark.slow


def _query(session: zenoh.Session, key: str, body: dict[str, object] | None = None) -> dict[str, object]:
    payload = json.dumps(body) if body is not None else None
    for reply in session.get(key, payload=payload, timeout=5.0):
        if reply.ok is not None:
            result: dict[str, object] = json.loads(reply.ok.payload.to_bytes())
            return result
    raise AssertionError(f"no reply from {key}")


def test_truth_mocap_and_live_link_control(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    offboard, remote = free_udp_ports(2)
    sim_config = tmp_path / "sim.toml"
    sim_config.write_text(
        f"""
[mavlink]
offboard_port = {offboard}
offboard_remote_port = {remote}
gcs_link = false
[zenoh]
mode = "client"
connect = ["{endpoint}"]
"""
    )
    mocap_config = tmp_path / "mocap.toml"
    mocap_config.write_text(f'[zenoh]\nmode = "client"\nconnect = ["{endpoint}"]\n[[bodies]]\nname = "vehicle1"\n')
    truths: list[tuple[float, bytes]] = []
    poses: list[bytes] = []
    lock = threading.Lock()

    def on_truth(sample: zenoh.Sample) -> None:
        with lock:
            truths.append((time.monotonic(), sample.payload.to_bytes()))

    def on_pose(sample: zenoh.Sample) -> None:
        with lock:
            poses.append(sample.payload.to_bytes())

    with started(["-m", "stack.router", "--listen", endpoint], tmp_path / "router.log"):
        time.sleep(1.0)
        session = zenoh_client(endpoint)
        try:
            session.declare_subscriber("sim/truth", on_truth)
            session.declare_subscriber("mocap/frame", on_pose)  # mocap's default form: whole frames
            with (
                started(["-m", "vehicle_sim", "--config", str(sim_config)], tmp_path / "sim.log") as sim,
                started(["-m", "mocap", "--config", str(mocap_config)], tmp_path / "mocap.log"),
            ):
                deadline = time.monotonic() + 15.0
                while time.monotonic() < deadline and (len(truths) < 100 or len(poses) < 50):
                    time.sleep(0.1)
                with lock:
                    truths.clear()
                time.sleep(2.0)
                with lock:
                    window = list(truths)

                peer = mavutil.mavlink_connection(f"udpin:127.0.0.1:{remote}", source_system=245, source_component=190)
                try:
                    assert peer.wait_heartbeat(timeout=5) is not None
                    cut = _query(session, "sim/vehicle1/link", {"uplink": {"loss": 1.0}})
                    peer.mav.command_long_send(1, 1, 176, 0, 1, 4, 3, 0, 0, 0, 0)
                    lost_ack = peer.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.5)
                    restored = _query(session, "sim/vehicle1/link", {"uplink": {}})
                    peer.mav.command_long_send(1, 1, 176, 0, 1, 4, 3, 0, 0, 0, 0)
                    ack = peer.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.5)
                    report = _query(session, "sim/vehicle1/link")
                    bad = _query(session, "sim/vehicle1/link", {"uplink": {"los": 0.5}})
                finally:
                    peer.close()
            assert sim.returncode == 0, (tmp_path / "sim.log").read_text()  # SIGTERM: clean exit
        finally:
            session.close()

    assert len(window) > 100, f"{len(window)} truth frames in 2 s"
    frames = [decode_truth_frame(payload) for _, payload in window]  # vehicle_sim's bytes, mocap's decoder
    assert all(f.names == ("vehicle1",) for f in frames)
    samples = [s for f in frames if (s := f.sample("vehicle1")) is not None]
    assert len(samples) == len(frames)
    seqs = [s.seq for s in samples]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    assert all(s.landed and not s.armed for s in samples)
    times = [s.sim_time_ns for s in samples]
    assert times == sorted(times)
    # 200 Hz by the simulator's own clock: one frame per 5 ms tick. Not the arrival rate, which a
    # busy host thins (vehicle_sim skips the ticks it is late for) without anything being wrong.
    gaps = sorted(b - a for a, b in itertools.pairwise(times))
    assert gaps[len(gaps) // 2] == 5_000_000, f"median truth step {gaps[len(gaps) // 2]} ns"
    assert poses and decode_frame(poses[-1]).names == ("vehicle1",)
    uplink = cut["uplink"]
    assert isinstance(uplink, dict) and uplink["profile"]["loss"] == 1.0
    assert lost_ack is None and ack is not None and ack.result == 0
    assert isinstance(restored["uplink"], dict) and restored["uplink"]["profile"]["loss"] == 0.0
    counters = report["uplink"]
    assert isinstance(counters, dict) and counters["counters"]["dropped_loss"] >= 1
    assert "error" in bad and "los" in str(bad["error"])
