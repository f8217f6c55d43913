"""The constrained MPC through the whole stack in memory (mocap noise, the estimator, vehicle_sim's
rate loop and motors): the fastest goto a command takes, 2 m in one second, whose reference asks
for about 50 degrees of tilt. The closed form follows it (past 60 degrees); the constrained law
keeps the tuning's tilt limit, arrives, and the gateway counts where each tick's moves came from."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from gateway.config import shipped_vehicle
from gateway.control.tuning import default_tuning
from gateway.core import GatewaySettings
from gateway.supervisor import State
from stack.in_memory import stack
from vehicle_sim.link import LinkProfile
from vehicle_sim.model import preset
from vehicle_sim.sim import SimSettings, Simulation, VehicleSpec

TILT_DEG = 40.0


def _tilt_deg(q_wxyz: np.ndarray) -> float:
    w, x, y, z = q_wxyz / np.linalg.norm(q_wxyz)
    return math.degrees(math.acos(min(1.0, w * w - x * x - y * y + z * z)))


def _fast_goto(controller: str) -> tuple[float, float, dict[str, int]]:
    """The largest tilt during the move and after (deg), the error 3 s after the move's end (m),
    and the gateway's qp:* counters."""
    spec = VehicleSpec("vehicle1", preset("iris"), np.zeros(3), 1, 14580, ("127.0.0.1", 14540))
    sim = Simulation([spec], SimSettings(uplink=LinkProfile(), downlink=LinkProfile(), seed=7), 0.0)
    tuning = replace(default_tuning(), max_tilt_rad=math.radians(TILT_DEG))
    settings = GatewaySettings(shipped_vehicle("iris"), tuning, controller=controller, mission_step_test=False)
    s = stack(settings, sim)
    s.take_off_and_hover()
    s.command("goto", {"position_ned_m": [-1.0, 0.0, -1.0], "speed_m_s": 0.5})
    s.run(8.0)
    s.command("goto", {"position_ned_m": [1.0, 0.0, -1.0], "speed_m_s": 3.0})  # the fence allows +-1.28 m at 3.75 m/s
    max_tilt = 0.0
    for _ in range(400):
        s.run(0.01)
        max_tilt = max(max_tilt, _tilt_deg(s.sim.truth(0).q_wxyz))
    assert s.gateway.supervisor.state is State.TRACKING or s.gateway.supervisor.state is State.HOLD
    error = float(np.linalg.norm(s.sim.truth(0).position_ned_m - np.array([1.0, 0.0, -1.0])))
    counters = {k: v for k, v in s.gateway.counters.items() if k.startswith("qp:")}
    return max_tilt, error, counters


@pytest.mark.slow
def test_the_fastest_goto_keeps_the_tilt_limit_and_arrives() -> None:
    closed_tilt, closed_error, closed_counts = _fast_goto("mpc")
    assert closed_tilt > TILT_DEG + 10.0, closed_tilt  # what the limit is for
    assert closed_counts == {}
    tilt, error, counts = _fast_goto("mpc-constrained")
    assert tilt < TILT_DEG + 3.0, tilt
    assert error < 0.05 and closed_error < 0.05, (error, closed_error)
    assert counts.get("qp:solved", 0) > 3 and counts.get("qp:free", 0) > 100, counts
    assert set(counts) <= {"qp:solved", "qp:free"}, counts  # no tick fell back
