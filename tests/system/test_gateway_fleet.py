"""One gateway process flies two vehicles at once along different trajectories (a figure-8 and a
circle), each on its own MAVLink port and keys. Real processes on loopback (stack/fleet.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from stack.fleet import fleet_stack, gateway_logs
from stack.launch import errors_by_phase

pytestmark = pytest.mark.slow


def test_two_vehicles_fly_a_figure_eight_and_a_circle_from_one_gateway(tmp_path: Path) -> None:
    plan = {"vehicle1": "figure8", "vehicle2": "circle"}
    with fleet_stack(tmp_path, 2, spacing_m=2.0) as fleet:
        assert fleet.wait_for_state(fleet.names, {"connected"}, 30.0), "vehicles or mocap never came up"
        for name in fleet.names:
            assert fleet.command(name, {"command": "start"}) == {"accepted": "start", "detail": "start"}
        assert fleet.wait_for_state(fleet.names, {"tracking"}, 30.0), "no take-off"
        assert fleet.wait_for_phase(fleet.names, {"hover"}, 15.0), "never reached the mission's hover"
        for name, shape in plan.items():
            reply = fleet.command(name, {"command": "trajectory", "name": shape, "laps": 1, "speed": 2.0})
            assert reply == {"accepted": "trajectory", "detail": "track"}
        # lead-in 4 s, one lap at twice the speed (10 s and 6.3 s), lead-out 4 s, then the hold
        assert fleet.wait_for_phase(fleet.names, {"hold"}, 60.0), "the trajectories did not finish"
        for name in fleet.names:
            fleet.command(name, {"command": "land"})
        assert fleet.wait_for_state(fleet.names, {"landed"}, 30.0), "did not land"
        truth = fleet.truth
    logs = gateway_logs(tmp_path, list(plan))
    for name, shape in plan.items():
        rows, report = logs[name]
        flown = [r for r in rows if r["phase"] == shape and r["reference"] is not None]
        assert len(flown) > 50, f"{name} flew no {shape}: {report['transitions']}"
        errors = errors_by_phase(rows, truth[name])[shape]
        positions = [p for p in (truth[name].at(r["t"]) for r in flown) if p is not None]
        assert len(errors) > 0.9 * len(flown)
        assert float(np.sqrt(np.mean(np.square(errors)))) < 0.05, f"{name} {shape}"
        span = np.ptp(np.array(positions), axis=0)
        if shape == "figure8":  # 0.6 m amplitude in x and y: 1.2 m across both
            assert span[0] > 1.0 and span[1] > 1.0
        else:  # a 0.5 m circle: 1.0 m across
            assert 0.8 < span[0] < 1.2 and 0.8 < span[1] < 1.2
        assert [t[2] for t in report["transitions"]][-1] == "landed"
    start1, start2 = (np.array(next(r["estimate"] for r in logs[n][0] if r["estimate"])) for n in plan)
    assert abs((start2 - start1)[1] - 2.0) < 0.1  # two vehicles, 2 m apart, each from its own mocap body
