"""The gateway's pose decoder reads the golden vectors that mocap's encoder writes (docs/wire.md)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gateway.pose_wire import JSON_ENCODING, NATIVE_ENCODING, PoseRejected, WirePose, decode

GOLDEN = json.loads((Path(__file__).parent / "golden" / "pose_v1.json").read_text())["cases"]
FRAMES = {"ned": 0, "z_up": 1, "y_up": 2}


def _check(pose: WirePose, c: dict[str, Any], full: bool = True) -> None:
    assert pose.capture_time_ns == c["capture_time_ns"]
    assert pose.position_m.tolist() == c["position_m"] and pose.q_wxyz.tolist() == c["q_wxyz"]
    assert pose.frame_id == FRAMES[c["frame"]]
    if full:
        assert (pose.seq, pose.valid, pose.host_stamped, pose.quality) == (
            c["seq"],
            c["valid"],
            c["host_stamped"],
            c["quality"],
        )


@pytest.mark.parametrize("case", GOLDEN, ids=[c["sample"]["body"] for c in GOLDEN])
def test_every_golden_form_decodes_to_the_same_pose(case: dict[str, Any]) -> None:
    c = case["sample"]
    _check(decode(bytes.fromhex(case["native_hex"]), NATIVE_ENCODING), c)
    _check(decode(case["json"].encode(), JSON_ENCODING), c)
    _check(decode(bytes.fromhex(case["cdr_hex"]), "application/cdr;geometry_msgs/msg/PoseStamped"), c, full=False)


@given(st.binary(max_size=200), st.sampled_from([NATIVE_ENCODING, JSON_ENCODING, "application/cdr", "text/plain"]))
def test_any_bytes_decode_or_are_rejected_as_malformed(data: bytes, encoding: str) -> None:
    try:
        pose = decode(data, encoding)
    except PoseRejected as rejection:
        assert rejection.reason == "malformed"
    else:
        assert isinstance(pose, WirePose) and np.shape(pose.q_wxyz) == (4,)


@pytest.mark.parametrize(
    ("body", "why"),
    [
        (b"[" * 5000 + b"]" * 5000, "RecursionError"),
        (b'{"v": 1, "p": [true, 0, 0], "q": [1, 0, 0, 0], "frame": "ned", "seq": 1, "t_ns": 1}', "not booleans"),
        (b'{"v": 1, "p": "abc", "q": [1, 0, 0, 0], "frame": "ned", "seq": 1, "t_ns": 1}', "3 numbers"),
        (b'{"v": 1, "p": [0, 0, 0], "q": [1, 0, 0, 0], "frame": "ned", "seq": 1, "t_ns": 1e400}', "integers"),
        (
            b'{"v": 1, "p": [0, 0, 0], "q": [1, 0, 0, 0], "frame": "ned", "seq": 1, "t_ns": 10000000000000000000000}',
            "outside the native form",
        ),
        (
            b'{"v": 1, "p": [0, 0, 0], "q": [1, 0, 0, 0], "frame": "ned", "seq": -1, "t_ns": 1}',
            "outside the native form",
        ),
    ],
)
def test_hostile_json_poses_are_rejected_as_malformed(body: bytes, why: str) -> None:
    with pytest.raises(PoseRejected, match=why) as rejection:
        decode(body, JSON_ENCODING)
    assert rejection.value.reason == "malformed"
