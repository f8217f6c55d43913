"""System test: router, a truth publisher and the simulated mocap source as separate processes.

A subscriber in this test sees poses at the configured rate whose error to the truth matches the
configured noise. Loopback only; every process is stopped by PID.
"""

from __future__ import annotations

import json
import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from mocap.frame_wire import FRAME_ENCODING, decode_frame
from mocap.frames import pose_to_ned
from stack.launch import free_tcp_port, started, zenoh_client
from tests.support.truth import circle_truth

NOISE_M = 0.001
RATE_HZ = 100.0


def _config(tmp_path: Path, endpoint: str) -> Path:
    path = tmp_path / "mocap.toml"
    path.write_text(
        f"""
[zenoh]
mode = "client"
connect = ["{endpoint}"]
[publish]
stats_period_s = 0.5
[source]
kind = "sim"
[[bodies]]
name = "vehicle1"
[sim]
seed = 4
rate_hz = {RATE_HZ}
position_noise_std_m = {NOISE_M}
dropout_probability = 0.0
occlusion_rate_per_s = 0.0
outlier_probability = 0.0
"""
    )
    return path


@pytest.mark.slow
def test_sim_source_over_a_router_publishes_noisy_poses_at_its_rate(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    received: list[tuple[float, bytes, str]] = []
    stats: list[dict[str, object]] = []
    lock = threading.Lock()

    def on_pose(sample: zenoh.Sample) -> None:
        with lock:
            received.append((time.monotonic(), sample.payload.to_bytes(), str(sample.encoding)))

    with started(["-m", "stack.router", "--listen", endpoint], tmp_path / "router.log"):
        time.sleep(1.0)
        session = zenoh_client(endpoint)
        try:
            session.declare_subscriber("mocap/frame", on_pose)  # the default form: one frame per capture
            session.declare_subscriber("stats/mocap", lambda s: stats.append(json.loads(s.payload.to_bytes())))
            with (
                started(
                    ["-m", "tests.support.truth_publisher", "--connect", endpoint, "--duration", "30"],
                    tmp_path / "truth.log",
                ),
                started(["-m", "mocap", "--config", str(_config(tmp_path, endpoint))], tmp_path / "mocap.log") as mocap,
            ):
                deadline = time.monotonic() + 20.0
                while time.monotonic() < deadline and len(received) < 50:
                    time.sleep(0.1)
                with lock:
                    received.clear()
                time.sleep(4.0)
                assert mocap.poll() is None, (tmp_path / "mocap.log").read_text()
            with lock:
                window = list(received)
        finally:
            session.close()
    log = (tmp_path / "mocap.log").read_text()
    assert len(window) > 0, log
    duration = window[-1][0] - window[0][0]
    rate = (len(window) - 1) / duration
    assert abs(rate - RATE_HZ) < 0.1 * RATE_HZ, f"rate {rate:.1f} Hz"
    assert {encoding for _, _, encoding in window} == {FRAME_ENCODING}
    samples = [decode_frame(payload).samples()[0] for _, payload, _ in window]
    seqs = [s.seq for s in samples]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    errors = []
    for s in samples:
        truth = circle_truth(0, s.capture_time_ns * 1e-9)
        position_ned, _ = pose_to_ned(s.position_m, s.q_wxyz, s.frame)
        errors.append(position_ned - truth.position_ned_m)
    err = np.array(errors)
    n = len(err)
    for axis in range(3):
        assert abs(float(np.std(err[:, axis])) - NOISE_M) < 5 * NOISE_M / math.sqrt(2 * n)
        assert abs(float(np.mean(err[:, axis]))) < 5 * NOISE_M / math.sqrt(n)
    assert stats and stats[-1]["source"] == "sim"
    published = stats[-1]["poses_published"]
    assert isinstance(published, int) and published > 0
