"""Bad input never reaches the wire; replay logs and config files fail with file, place and rule."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from mocap.config import load_config
from mocap.errors import MocapConfigError
from mocap.frames import WorldFrame
from mocap.gate import PoseGate
from mocap.pose import PoseSample
from mocap.replay import ReplayCore, read_log

CONFIGS = Path(__file__).resolve().parents[3] / "configs" / "mocap"


def _pose(t_ns: int, p: list[float] | None = None, q: list[float] | None = None, body: str = "cf1") -> PoseSample:
    return PoseSample(body, 0, t_ns, np.array(p or [0.0, 0.0, 1.0]), np.array(q or [1.0, 0, 0, 0]), WorldFrame.Z_UP)


def test_gate_rejects_each_kind_of_bad_pose_and_counts_it(caplog: pytest.LogCaptureFixture) -> None:
    gate = PoseGate({"cf1_vicon": "cf1"}, "test")
    assert gate.body_for("cf1_vicon") == "cf1"
    with caplog.at_level(logging.WARNING, logger="mocap.gate"):
        assert gate.body_for("stranger") is None
        assert gate.admit(_pose(10))
        assert not gate.admit(_pose(20, p=[float("nan"), 0, 0]))
        assert not gate.admit(_pose(30, q=[2.0, 0, 0, 0]))
        assert not gate.admit(_pose(10))  # back in time
        assert not gate.admit(_pose(5))
        assert gate.admit(_pose(40))
    assert gate.counters == {
        "unknown_body": 1,
        "published": 2,
        "non_finite": 1,
        "non_unit_quaternion": 1,
        "time_not_increasing": 2,
    }
    text = caplog.text
    assert "rigid body 'stranger' is not in the name map" in text
    assert "non_unit_quaternion" in text and "time_not_increasing" in text


def test_gate_logs_a_repeated_fault_only_now_and_then(caplog: pytest.LogCaptureFixture) -> None:
    gate = PoseGate({}, "test", log_every=100)
    with caplog.at_level(logging.WARNING, logger="mocap.gate"):
        for _ in range(250):
            gate.body_for("ghost")
    assert gate.counters["unknown_body"] == 250
    assert len(caplog.records) == 3  # the 1st, 100th and 200th


def test_replay_csv_keeps_recorded_spacing_scaled_by_speed(tmp_path: Path) -> None:
    log = tmp_path / "flight.csv"
    log.write_text(
        "t_s,body,x,y,z,qw,qx,qy,qz\n10.0,cf1,0,0,1,1,0,0,0\n10.5,cf1,0.1,0,1,1,0,0,0\n11.0,cf2,0.2,0,1,1,0,0,0,\n"
    )
    rows = read_log(log)
    core = ReplayCore(rows, speed=2.0)
    core.start(100.0)
    assert core.get_timer() == 100.0
    assert [s.capture_time_ns for s in core.poses_to_send(100.0)] == [10_000_000_000]
    assert core.get_timer() == pytest.approx(100.25)
    assert core.poses_to_send(100.2) == []
    assert len(core.poses_to_send(100.5)) == 2
    assert core.finished and core.get_timer() is None


def test_replay_jsonl_with_frames_and_validity(tmp_path: Path) -> None:
    log = tmp_path / "flight.jsonl"
    log.write_text(
        '{"t_s": 1, "body": "cf1", "x": 1, "y": 2, "z": 3, "qw": 1, "qx": 0, "qy": 0, "qz": 0, "frame": "y_up"}\n'
        "\n"
        '{"t_s": 2, "body": "cf1", "x": 1, "y": 2, "z": 3, "qw": 1, "qx": 0, "qy": 0, "qz": 0, "valid": false}\n'
    )
    rows = read_log(log)
    assert [r.sample.frame for r in rows] == [WorldFrame.Y_UP, WorldFrame.Z_UP]
    assert [r.sample.valid for r in rows] == [True, False]
    assert [r.sample.seq for r in rows] == [0, 1]


@pytest.mark.parametrize(
    ("name", "text", "where", "rule"),
    [
        ("a.csv", "t_s,body,x,y,z,qw,qx,qy\n1,cf1,0,0,0,1,0,0\n", "line 2", "missing qz"),
        ("b.csv", "t_s,body,x,y,z,qw,qx,qy,qz\n1,cf1,zero,0,0,1,0,0,0\n", "line 2", "could not convert"),
        ("c.jsonl", "{not json}\n", "line 1", "is not JSON"),
        ("d.jsonl", "[1, 2]\n", "line 1", "JSON object"),
        ("e.txt", "", "-", ".csv or .jsonl"),
        ("f.csv", "t_s,body,x,y,z,qw,qx,qy,qz\n", "-", "holds no poses"),
    ],
)
def test_bad_replay_logs_name_file_line_and_rule(tmp_path: Path, name: str, text: str, where: str, rule: str) -> None:
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(MocapConfigError) as err:
        read_log(path)
    assert err.value.file == str(path) and err.value.key == where and rule in err.value.rule


@pytest.mark.parametrize("name", ["sim.toml", "vicon.toml", "ros2.toml"])
def test_shipped_configs_load(name: str) -> None:
    config = load_config(CONFIGS / name)
    assert config.bodies


BASE = '[source]\nkind = "sim"\n[[bodies]]\nname = "cf1"\n'


@pytest.mark.parametrize(
    ("text", "key", "rule"),
    [
        ("", "bodies", "at least one"),
        (BASE + "[sim]\nrate_hz = 500\n", "sim.rate_hz", "50..360"),
        (BASE + "[sim]\nrate_hz = true\n", "sim.rate_hz", "must be a number"),
        (BASE + "[sim]\nrat_hz = 100\n", "sim.rat_hz", "unknown key"),
        (BASE + '[sim]\nframe = "x_up"\n', "sim.frame", "must be one of"),
        (BASE.replace('"sim"', '"kinect"'), "source.kind", "must be one of"),
        (BASE.replace('"cf1"', '"a/b"'), "bodies[0].name", "without /"),
        (BASE + '[[bodies]]\nname = "cf1"\n', "bodies", "unique"),
        (BASE + '[zenoh]\nmode = "router"\n', "zenoh.mode", "peer, client"),
        (BASE + "[zenoh]\nconnect = [1]\n", "zenoh.connect", "list of strings"),
        (BASE.replace('"sim"', '"replay"'), "replay.path", "required"),
        (BASE + "[sdk]\nframe_timeout_s = 0\n", "sdk.frame_timeout_s", "positive"),
        ("[sourc]\n" + BASE, "sourc", "unknown key"),
        (BASE.replace('"cf1"', '"twenty-one-bytes-long"'), "bodies[0].name", "1..20 UTF-8 bytes"),
        (BASE + '[publish]\nencoding = "poses"\n', "publish.encoding", "must be one of frame, poses_ros2dds"),
        ("kind = ", "-", "not valid TOML"),
    ],
)
def test_bad_configs_name_file_key_and_rule(tmp_path: Path, text: str, key: str, rule: str) -> None:
    path = tmp_path / "mocap.toml"
    path.write_text(text)
    with pytest.raises(MocapConfigError) as err:
        load_config(path)
    assert err.value.file == str(path)
    assert err.value.key == key
    assert rule in err.value.rule


def test_frames_are_the_default_form_and_long_names_may_go_per_body(tmp_path: Path) -> None:
    path = tmp_path / "mocap.toml"
    path.write_text(BASE)
    assert load_config(path).publish.encoding == "frame" and load_config(path).publish.frame_key == "mocap/frame"
    path.write_text(BASE.replace('"cf1"', '"twenty-one-bytes-long"') + '[publish]\nencoding = "native"\n')
    assert load_config(path).bodies[0].name == "twenty-one-bytes-long"
