"""System tests of the ROS 2 and replay sources: real mocap processes over a router on loopback."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import zenoh

from mocap.frame_wire import decode_frame
from mocap.frames import WorldFrame
from mocap.pose import PoseSample
from mocap.wire import decode_native, encode_cdr, rmw_zenoh_key, ros2dds_key
from stack.launch import free_tcp_port, started, zenoh_client


@contextmanager
def _router_and_session(tmp_path: Path) -> Iterator[tuple[str, zenoh.Session]]:
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    with started(["-m", "stack.router", "--listen", endpoint], tmp_path / "router.log"):
        time.sleep(1.0)
        session = zenoh_client(endpoint)
        try:
            yield endpoint, session
        finally:
            session.close()


class _Collector:
    """A body's poses, from native per-body samples or from frames (mocap's default form), and the
    latest stats record, gathered from Zenoh's callback thread."""

    def __init__(self, session: zenoh.Session, body: str) -> None:
        self.poses: list[PoseSample] = []
        self.stats: dict[str, object] = {}
        self._body = body
        self._lock = threading.Lock()
        session.declare_subscriber(f"mocap/{body}/pose", self._on_pose)
        session.declare_subscriber("mocap/frame", self._on_frame)
        session.declare_subscriber("stats/mocap", self._on_stats)

    def _on_pose(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.poses.append(decode_native(self._body, sample.payload.to_bytes()))

    def _on_frame(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.poses += [s for s in decode_frame(sample.payload.to_bytes()).samples() if s.body == self._body]

    def _on_stats(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.stats = json.loads(sample.payload.to_bytes())

    def wait_for(self, count: int, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and len(self.poses) < count:
            time.sleep(0.05)


def _ros2_config(path: Path, endpoint: str, convention: str) -> Path:
    path.write_text(
        f"""
[zenoh]
mode = "client"
connect = ["{endpoint}"]
[publish]
stats_period_s = 0.3
[source]
kind = "ros2"
[[bodies]]
name = "vehicle1"
source_name = "/vrpn_mocap/cf1/pose"
[ros2]
convention = "{convention}"
frame = "y_up"
"""
    )
    return path


@pytest.mark.slow
@pytest.mark.parametrize("convention", ["ros2dds", "rmw_zenoh"])
def test_ros2_posestamped_input_is_republished_natively(tmp_path: Path, convention: str) -> None:
    with _router_and_session(tmp_path) as (endpoint, session):
        collector = _Collector(session, "vehicle1")
        config = _ros2_config(tmp_path / "mocap.toml", endpoint, convention)
        key = ros2dds_key("/vrpn_mocap/cf1/pose") if convention == "ros2dds" else rmw_zenoh_key("/vrpn_mocap/cf1/pose")
        with started(["-m", "mocap", "--config", str(config)], tmp_path / "mocap.log") as mocap:
            time.sleep(2.0)
            publisher = session.declare_publisher(key)
            ros_start = time.time_ns()  # a ROS driver stamps with ROS time: the wall clock's epoch
            mono_start = time.monotonic_ns()
            for k in range(20):
                pose = PoseSample(
                    "cf1",
                    0,
                    ros_start + k * 10_000_000,
                    np.array([0.1 * k, 1.0, 2.0]),
                    np.array([1.0, 0, 0, 0]),
                    WorldFrame.Z_UP,
                )
                publisher.put(encode_cdr(pose, frame_id="world"))
                time.sleep(0.01)
            publisher.put(b"\x00\x01\x00\x00garbage")
            collector.wait_for(20, 5.0)
            time.sleep(0.8)
            assert mocap.poll() is None, (tmp_path / "mocap.log").read_text()
    poses = collector.poses
    assert len(poses) == 20, (tmp_path / "mocap.log").read_text()
    assert [p.seq for p in poses] == list(range(20))
    assert all(p.frame is WorldFrame.Y_UP for p in poses)  # frame_id 'world' is not a label: configured frame
    np.testing.assert_allclose([p.position_m[0] for p in poses], [0.1 * k for k in range(20)])
    # Republished on this host's monotonic clock (the gateway's), the spacing kept to the microsecond.
    assert abs(poses[3].capture_time_ns - (mono_start + 30_000_000)) < 50_000_000
    assert np.ptp(np.diff([p.capture_time_ns for p in poses])) < 20_000
    assert collector.stats.get("cdr_rejected") == 1


@pytest.mark.slow
def test_replay_plays_a_log_and_exits(tmp_path: Path) -> None:
    log = tmp_path / "flight.csv"
    rows = ["t_s,body,x,y,z,qw,qx,qy,qz"]
    rows += [f"{5 + k * 0.01:.2f},cf1,{k * 0.01:.2f},0,1,1,0,0,0" for k in range(50)]
    rows.insert(10, "5.085,cf1,nan,0,1,1,0,0,0")  # a driver's lost-body NaN: refused, counted
    log.write_text("\n".join(rows) + "\n")
    with _router_and_session(tmp_path) as (endpoint, session):
        collector = _Collector(session, "vehicle1")
        config = tmp_path / "mocap.toml"
        config.write_text(
            f"""
[zenoh]
mode = "client"
connect = ["{endpoint}"]
[publish]
stats_period_s = 0.2
[source]
kind = "replay"
[[bodies]]
name = "vehicle1"
source_name = "cf1"
[replay]
path = "flight.csv"
speed = 1.0
"""
        )
        with started(["-m", "mocap", "--config", str(config)], tmp_path / "mocap.log") as mocap:
            mocap.wait(timeout=30.0)
            assert mocap.returncode == 0
        text = (tmp_path / "mocap.log").read_text()
    assert "replay of" in text and "finished" in text
    assert '"non_finite": 1' in text
    assert '"poses_published": 50' in text
    times = [p.capture_time_ns for p in collector.poses]
    assert times == sorted(times) and len(times) <= 50


@pytest.mark.slow
def test_rmw_zenoh_output_is_discoverable_stamped_on_ros_time_in_enu_with_rmw_zenohs_attachment(
    tmp_path: Path,
) -> None:
    from mocap.ros_out import ADMIN_SPACE  # noqa: PLC0415

    with _router_and_session(tmp_path) as (endpoint, session):
        config = _ros2_config(tmp_path / "mocap.toml", endpoint, "ros2dds")
        text = config.read_text().replace("stats_period_s = 0.3", 'stats_period_s = 0.3\nencoding = "rmw_zenoh"')
        config.write_text(text.replace('frame = "y_up"', 'frame = "z_up"'))
        got: list[tuple[bytes, bytes | None]] = []
        out_key = rmw_zenoh_key("/mocap/vehicle1/pose")
        session.declare_subscriber(
            out_key,
            lambda s: got.append((s.payload.to_bytes(), s.attachment.to_bytes() if s.attachment is not None else None)),
        )
        with started(["-m", "mocap", "--config", str(config)], tmp_path / "mocap.log") as mocap:
            time.sleep(2.0)
            replies = session.liveliness().get(f"{ADMIN_SPACE}/0/**", timeout=3.0)
            tokens = [str(reply.ok.key_expr) for reply in replies if reply.ok is not None]
            publisher = session.declare_publisher(ros2dds_key("/vrpn_mocap/cf1/pose"))
            stamps = []
            for _ in range(10):
                stamps.append(time.time_ns())
                pose = PoseSample(
                    "cf1", 0, stamps[-1], np.array([1.0, 2.0, 3.0]), np.array([1.0, 0, 0, 0]), WorldFrame.Z_UP
                )
                publisher.put(encode_cdr(pose, frame_id="world"))
                time.sleep(0.02)
            deadline = time.monotonic() + 5.0
            while len(got) < 10 and time.monotonic() < deadline:
                time.sleep(0.05)
            assert mocap.poll() is None, (tmp_path / "mocap.log").read_text()
    node = [t for t in tokens if "/NN/" in t]
    publishers = [t for t in tokens if "/MP/" in t]
    assert len(node) == 1 and node[0].endswith("/NN/%/%/mocap"), tokens
    assert (
        len(publishers) == 1
        and "/MP/%/%/mocap/%mocap%vehicle1%pose/geometry_msgs::msg::dds_::PoseStamped_/" in publishers[0]
    )
    assert len(got) == 10, (tmp_path / "mocap.log").read_text()
    from mocap.wire import decode_cdr  # noqa: PLC0415

    first = decode_cdr("vehicle1", got[0][0], 0, WorldFrame.NED)
    assert abs(first.capture_time_ns - stamps[0]) < 2_000_000  # ROS time in, ROS time out
    np.testing.assert_allclose(first.position_m, [-2.0, 1.0, 3.0])  # z_up (1, 2, 3) in REP 103 ENU
    sequence = [int.from_bytes(a[:8], "little") for _, a in got if a is not None]
    assert sequence == list(range(1, 11)) and all(len(a) == 32 for _, a in got if a is not None)
