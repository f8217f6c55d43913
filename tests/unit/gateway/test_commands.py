"""The operator-command protocol: parsing refuses everything that is not a command, arguments are
finite numbers and not bools, and a path is checked whole against the shrunk fence and the floor."""

from __future__ import annotations

import re

import numpy as np
import pytest

from gateway.commands import SafetySettings, check_path, checked_arguments, parse_command
from gateway.references import goto_mission, trajectory_mission

HOVER = np.array([0.0, 0.0, -0.8])


@pytest.mark.parametrize(
    ("body", "why"),
    [
        (b"[" * 2000 + b"]" * 2000, "RecursionError"),
        (b"\xff\xfe\xfd", "expected JSON"),
        (b'["start"]', "JSON object"),
        (b'{"command": 7}', "JSON object"),
        (b'{"command": "barrel_roll"}', "unknown command"),
        (b'{"command": "land", "pad": "' + b"x" * 5000 + b'"}', "at most 4096 bytes"),
    ],
)
def test_anything_but_a_command_is_refused_with_a_reason(body: bytes, why: str) -> None:
    with pytest.raises(ValueError, match=why):
        parse_command(body)


def test_a_command_parses_into_its_name_and_arguments() -> None:
    assert parse_command(b'{"command": "goto", "position_ned_m": [0, 0, -1]}') == (
        "goto",
        {"position_ned_m": [0, 0, -1]},
    )


@pytest.mark.parametrize(
    ("args", "why"),
    [
        ({"position_ned_m": [True, 0, -1]}, "three finite numbers"),
        ({"position_ned_m": [1e300, 0, -1]}, "beyond 1000 m"),
        ({"position_ned_m": [0, 0, float("nan")]}, "three finite numbers"),
        ({"position_ned_m": [0, 0, -1], "speed_m_s": False}, "speed_m_s"),
    ],
)
def test_goto_arguments_are_finite_numbers_not_bools(args: dict[str, object], why: str) -> None:
    with pytest.raises(ValueError, match=why):
        checked_arguments("goto", args)


@pytest.mark.parametrize("speed", [0.05, 8.5, True, float("nan")])
def test_trajectory_speed_lies_in_0_1_to_8(speed: object) -> None:
    with pytest.raises(ValueError, match=re.escape("trajectory speed must lie in 0.1..8")):
        checked_arguments("trajectory", {"speed": speed})
    assert checked_arguments("trajectory", {"speed": 8})["speed"] == 8.0


def test_trajectory_laps_are_not_bools() -> None:
    with pytest.raises(ValueError, match="laps"):
        checked_arguments("trajectory", {"laps": True})


@pytest.mark.parametrize(
    ("target", "why"),
    [
        ([8.0, 0.0, -0.4], "geofence"),  # past the +-5 m fence
        ([4.9, 0.0, -0.8], "stopping margin"),  # inside the fence, not inside its margin
        ([0.0, 0.0, 0.4], "above the ground"),  # into the floor
        ([0.0, 0.0, -0.1], "above the ground"),  # 10 cm above it
    ],
)
def test_a_goto_whose_path_leaves_the_shrunk_fence_or_nears_the_floor_is_refused(target: list[float], why: str) -> None:
    mission = goto_mission(0.0, HOVER, np.array(target), 0.5, 0.0)
    with pytest.raises(ValueError, match=why):
        check_path(mission, 0.0, SafetySettings())


def test_a_goto_inside_the_margins_and_the_paper_figure8_pass() -> None:
    check_path(goto_mission(0.0, HOVER, np.array([4.0, -3.0, -1.5]), 0.5, 0.0), 0.0, SafetySettings())
    check_path(trajectory_mission(0.0, HOVER, "figure8", 1, 1.0, 0.0), 0.0, SafetySettings())


def test_the_margin_grows_with_the_speed_of_the_path() -> None:
    tight = SafetySettings(
        geofence_min_ned_m=np.array([-1.0, -1.0, -3.0]), geofence_max_ned_m=np.array([1.0, 1.0, 0.0])
    )
    check_path(trajectory_mission(0.0, HOVER, "figure8", 1, 1.0, 0.0), 0.0, tight)  # 0.6 m, slow: fits
    with pytest.raises(ValueError, match="stopping margin"):
        check_path(trajectory_mission(0.0, HOVER, "figure8", 1, 4.0, 0.0), 0.0, tight)  # 4x as fast: does not
