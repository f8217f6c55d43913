"""The operator-command protocol: parsing, arguments, and the whole path against the fence. Pure.

A command is a JSON object ``{"command": name, ...args}`` (docs/gateway.md); ``parse_command``
refuses anything else with a ValueError (deep nesting, bad UTF-8, oversized bodies included).
A goto or trajectory is refused (ValueError naming the rule and the value) unless every point of
its path, sampled at 20 Hz up to where it comes to rest, lies

  * inside the geofence shrunk on every side by a stopping margin: per axis v²/(2·a_max) at the
    path's peak speed along that axis (how far the vehicle needs to stop) + ``stopping_margin_m``;
    the fence's floor is the ground, NED z = 0, shrunk like every other side; and
  * at least ``min_height_m`` above the ground (z ≤ -min_height_m), whatever the margin.

Arguments must be finite numbers (bools are not numbers) of sane magnitude. The margins are
``[safety]`` keys (docs/security.md).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gateway.phases import Phase
from gateway.references import Mission
from mhg_geometry.rotations import FloatArray

MAX_COORDINATE_M = 1000.0
"""No lab is larger: a coordinate beyond this is a typo or an attack, refused before any maths."""
SAMPLE_HZ = 20.0
OWNERSHIP_COMMANDS = ("claim", "release")
"""Answered by the gateway's ownership rule (gateway/ownership.py), not the vehicle's core."""
COMMAND_NAMES = (
    "arm",
    "start",
    "takeoff",
    "hold",
    "resume",
    "land",
    "estop",
    "goto",
    "trajectory",
    *OWNERSHIP_COMMANDS,
)
MAX_COMMAND_BYTES = 4096
"""A command is a small JSON object; anything larger is refused before it is parsed."""


def parse_command(body: bytes) -> tuple[str, dict[str, Any]]:
    """``{"command": name, ...args}`` from a query's payload; ValueError says what is wrong (never
    anything else: deep nesting, bad UTF-8 and non-objects are all refused here)."""
    if len(body) > MAX_COMMAND_BYTES:
        raise ValueError(f"a command is at most {MAX_COMMAND_BYTES} bytes, got {len(body)}")
    try:
        request = json.loads(body)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
        raise ValueError(f'expected JSON {{"command": ..., args}}: {type(err).__name__}: {err}') from None
    if not isinstance(request, dict) or not isinstance(request.get("command"), str):
        raise ValueError('expected a JSON object {"command": "<name>", ...args}')
    name = request.pop("command")
    if name not in COMMAND_NAMES:
        raise ValueError(f"unknown command {name!r}; known: {', '.join(COMMAND_NAMES)}")
    return name, request


@dataclass(frozen=True, slots=True, eq=False)
class SafetySettings:
    """The fence and the margins commands are checked against (NED, m)."""

    geofence_min_ned_m: FloatArray = field(default_factory=lambda: np.array([-5.0, -5.0, -3.0]))
    geofence_max_ned_m: FloatArray = field(default_factory=lambda: np.array([5.0, 5.0, 0.0]))
    min_height_m: float = 0.2
    stopping_margin_m: float = 0.2
    max_deceleration_m_s2: float = 2.0


def is_number(value: object) -> bool:
    """A finite int or float, and not a bool."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def checked_arguments(name: str, args: dict[str, Any]) -> dict[str, Any]:
    """Validate goto/trajectory arguments, filling defaults; ValueError says which one is wrong."""
    if name == "goto":
        p = args.get("position_ned_m")
        if not (isinstance(p, list | tuple) and len(p) == 3 and all(is_number(c) for c in p)):
            raise ValueError(f"goto needs position_ned_m as three finite numbers, got {p!r}")
        if max(abs(float(c)) for c in p) > MAX_COORDINATE_M:
            raise ValueError(f"goto position_ned_m {p!r} is beyond {MAX_COORDINATE_M:g} m")
        speed = args.get("speed_m_s", 0.5)
        if not (is_number(speed) and 0.05 <= speed <= 3.0):
            raise ValueError(f"goto speed_m_s must lie in 0.05..3, got {speed!r}")
        return {"position_ned_m": [float(c) for c in p], "speed_m_s": float(speed)}
    kind = args.get("name", Phase.FIGURE8.value)
    laps, speed = args.get("laps", 1), args.get("speed", 1.0)
    if kind not in (Phase.FIGURE8, Phase.CIRCLE):
        raise ValueError(f"trajectory name must be figure8 or circle, got {kind!r}")
    if not (isinstance(laps, int) and not isinstance(laps, bool) and 1 <= laps <= 20):
        raise ValueError(f"trajectory laps must be 1..20, got {laps!r}")
    if not (is_number(speed) and 0.1 <= speed <= 8.0):
        raise ValueError(f"trajectory speed must lie in 0.1..8, got {speed!r}")
    return {"name": kind, "laps": laps, "speed": float(speed)}


def check_path(mission: Mission, start_s: float, safety: SafetySettings) -> None:
    """Refuse (ValueError) a mission whose path from ``start_s`` to rest leaves the shrunk fence or
    comes within ``min_height_m`` of the ground."""
    rest_s = mission.segments[-1].start_s  # every mission built by command ends in an endless hold
    times = np.arange(start_s, rest_s + 1.0 / SAMPLE_HZ, 1.0 / SAMPLE_HZ)
    window = mission.preview(times)
    positions, velocities = window.position_ned_m, window.velocity_ned_m_s
    if not (np.all(np.isfinite(positions)) and np.all(np.isfinite(velocities))):
        raise ValueError("the path is not finite")
    peak = np.max(np.abs(velocities), axis=0)  # per axis: the distance to stop along each
    margin = peak**2 / (2.0 * safety.max_deceleration_m_s2) + safety.stopping_margin_m
    low = safety.geofence_min_ned_m + margin
    high = safety.geofence_max_ned_m - margin
    high[2] = min(high[2], -safety.min_height_m)
    outside = np.any((positions < low) | (positions > high), axis=1)
    if np.any(outside):
        i = int(np.argmax(outside))
        point = np.round(positions[i], 3).tolist()
        where = f"the path reaches {point} at t+{times[i] - start_s:.1f} s"
        if positions[i][2] > high[2]:
            raise ValueError(
                f"{where}, below the lowest allowed height, {-high[2]:.2f} m above the ground (min_height_m "
                f"{safety.min_height_m:g}; the floor z = 0 less a stopping margin of {margin[2]:.2f} m)"
            )
        raise ValueError(
            f"{where}, outside the geofence {safety.geofence_min_ned_m.tolist()}.."
            f"{safety.geofence_max_ned_m.tolist()} shrunk by a stopping margin of {np.round(margin, 2).tolist()} m"
        )
