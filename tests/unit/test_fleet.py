"""The batched FleetController is the single Controller, row by row."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gateway.control.controller import Controller, FleetController, fleet_law
from gateway.control.setpoints import Estimate, FleetEstimate, Setpoint
from gateway.control.sigma import SigmaSingular
from gateway.control.trajectory import FigureEight, ReferencePoint
from gateway.control.tuning import default_tuning
from gateway.control.vehicle import ThrustCurve, VehicleParams
from stack.bench_output import median_of_runs

G = 9.80665
VEHICLE = VehicleParams("test", 0.6, 0.03, ThrustCurve(3.0 * 0.6 * G, 0.4))
ROOT = Path(__file__).resolve().parents[2]


def test_fleet_rows_equal_independent_controllers() -> None:
    rng = np.random.default_rng(1)
    count = 5
    refs = [FigureEight(t0_s=float(i), speed=1.0 + i) for i in range(count)]
    singles = [Controller(VEHICLE, default_tuning()) for _ in range(count)]
    fleet = FleetController(VEHICLE, default_tuning(), count)
    for k in range(6):
        now = 0.0625 * k
        pos = rng.normal(0, 0.3, (count, 3))
        vel = rng.normal(0, 0.5, (count, 3))
        quat = rng.normal(0, 0.05, (count, 4)) + np.array([1.0, 0, 0, 0])
        out = fleet.update(FleetEstimate(pos, vel, quat), refs, now)
        for i, single in enumerate(singles):
            one = single.update(Estimate(pos[i], vel[i], quat[i]), refs[i], now)
            assert isinstance(one, Setpoint)
            np.testing.assert_allclose(out.body_rates_frd_rad_s[i], one.body_rates_frd_rad_s, atol=1e-12)
            np.testing.assert_allclose(out.body_rate_accel_frd_rad_s2[i], one.body_rate_accel_frd_rad_s2, atol=1e-9)
            assert out.thrust_norm[i] == pytest.approx(one.thrust_norm, abs=1e-12)


@pytest.mark.parametrize("kind", ["mpc", "cascade"])
def test_a_tick_of_some_rows_at_their_own_times_equals_their_own_controllers(kind: str) -> None:
    """What the gateway's fleet tick does: the vehicles due, each on its own mission clock, in one update."""
    rng = np.random.default_rng(2)
    count = 4
    refs = [FigureEight(t0_s=0.3 * i, speed=1.0) for i in range(count)]
    law = fleet_law(kind, VEHICLE, default_tuning(), count)
    rows = [Controller(VEHICLE, default_tuning(), law=law, row=i) for i in range(count)]
    singles = [Controller(VEHICLE, default_tuning(), kind) for _ in range(count)]
    for k in range(8):
        due = np.array(sorted(rng.choice(count, size=int(rng.integers(1, count + 1)), replace=False)))
        now = 0.0625 * k + 0.01 * due  # each vehicle's own mission time
        pos = rng.normal(0, 0.3, (len(due), 3))
        vel = rng.normal(0, 0.5, (len(due), 3))
        quat = rng.normal(0, 0.05, (len(due), 4)) + np.array([1.0, 0, 0, 0])
        quat /= np.linalg.norm(quat, axis=1, keepdims=True)
        out = law.update(FleetEstimate(pos, vel, quat), [refs[i] for i in due], now, due)
        for j, i in enumerate(due):
            one = singles[i].update(Estimate(pos[j], vel[j], quat[j]), refs[i], float(now[j]))
            assert isinstance(one, Setpoint)
            np.testing.assert_allclose(out.body_rates_frd_rad_s[j], one.body_rates_frd_rad_s, atol=1e-12)
            assert out.thrust_norm[j] == pytest.approx(one.thrust_norm, abs=1e-12)
            assert rows[i].thrust_state_n == pytest.approx(singles[i].thrust_state_n, abs=1e-12)
    rows[1].reset(thrust_n=0.9 * VEHICLE.hover_thrust_n)  # one row's reset leaves the others as they were
    assert rows[1].thrust_state_n == pytest.approx(0.9 * VEHICLE.hover_thrust_n, abs=1e-12)
    assert rows[0].thrust_state_n == pytest.approx(singles[0].thrust_state_n, abs=1e-12)


def test_one_singular_vehicle_does_not_stop_the_others() -> None:
    fleet = FleetController(VEHICLE, replace(default_tuning(), thrust_norm_min=0.0), 3)
    fleet.reset(thrust_n=np.array([VEHICLE.hover_thrust_n, 0.0, VEHICLE.hover_thrust_n]))
    hover = ReferencePoint(np.array([0.0, 0.0, -1.0]))
    est = FleetEstimate(np.tile([0.0, 0.0, -1.0], (3, 1)), np.zeros((3, 3)), np.tile([1.0, 0, 0, 0], (3, 1)))
    out = fleet.update(est, [hover] * 3, 0.0)
    assert out.sigma is not None
    assert list(out.sigma.singular) == [False, True, False]
    assert isinstance(out.sigma.singular_reason(1), SigmaSingular)
    assert np.all(np.isfinite(out.body_rates_frd_rad_s)) and out.thrust_n[1] == 0.0
    assert fleet.thrust_state_n[1] == 0.0  # not advanced
    assert out.thrust_n[0] == pytest.approx(VEHICLE.hover_thrust_n)


def test_wrong_fleet_size_is_refused() -> None:
    fleet = FleetController(VEHICLE, default_tuning(), 2)
    est = FleetEstimate(np.zeros((3, 3)), np.zeros((3, 3)), np.tile([1.0, 0, 0, 0], (3, 1)))
    with pytest.raises(ValueError, match="expected 2 vehicles"):
        fleet.update(est, [ReferencePoint(np.zeros(3))] * 3, 0.0)


def _bench(script: str, *args: str, timeout_s: float = 120.0) -> tuple[str, list[dict[str, Any]]]:
    """Run bench/<script> with ``args``; its stdout and the JSON Lines records in it."""
    out = subprocess.run(
        [sys.executable, str(ROOT / "bench" / script), *args],
        check=True,
        capture_output=True,
        text=True,
        timeout=timeout_s,
    ).stdout
    return out, [json.loads(line) for line in out.splitlines()]


def test_the_median_of_runs_is_taken_figure_by_figure() -> None:
    """The real-process benches report each figure's own median over their runs (not one run's)."""
    runs = [{"p99": 1.0, "cpu": 9.0}, {"p99": 3.0, "cpu": 1.0}, {"p99": 2.0, "cpu": 5.0}]
    assert median_of_runs(runs) == {"p99": 2.0, "cpu": 5.0}
    with pytest.raises(ValueError, match="no runs"):
        median_of_runs([])


def test_control_tick_bench_prints_json_lines() -> None:
    """The bench's output format (not its speed) is part of the contract with docs/performance.md."""
    _, records = _bench("control_tick.py", "--repeats", "20", "--fleet", "4")
    seen = {(r["case"], r["metric"]) for r in records}
    for case in ("n=1", "n=4"):
        for metric in ("update_us_median", "update_us_p99", "baseline_us_median", "ratio_update_over_baseline"):
            assert (case, metric) in seen
    assert all(r["bench"] == "control_tick" and r["value"] > 0 for r in records)


def test_core_tick_bench_prints_json_lines() -> None:
    """Two vehicles in memory, half a second measured: every record the bench names, positive."""
    _, records = _bench("core_tick.py", "--fleet", "2", "--window", "0.5")
    metrics = {r["metric"] for r in records if r["case"] == "n=2"}
    assert metrics == {
        "tick_us_median",
        "tick_us_p99",
        "frame_us_median",
        "baseline_us_median",
        "ratio_tick_over_baseline",
    }
    assert all(r["bench"] == "core_tick" and r["value"] > 0 for r in records)


def test_sim_speed_bench_prints_json_lines() -> None:
    _, records = _bench("sim_speed.py", "--seconds", "0.2", "--counts", "1", "3", timeout_s=300.0)
    seen = {(r["case"], r["metric"]) for r in records}
    cases = {f"n={n}/{t}" for n in (1, 3) for t in ("px4-default", "trimmed")}
    assert seen == {(c, "realtime_factor") for c in cases} | {
        ("n=1", "baseline_steps_per_s"),
        ("n=3", "baseline_steps_per_s"),
    }
    assert all(r["bench"] == "sim_speed" and r["value"] > 0 for r in records)
    speed = {r["case"]: r for r in records if r["metric"] == "realtime_factor"}
    assert all(r["vehicles_armed"] == int(r["case"][2:].split("/")[0]) for r in speed.values())
    for n in (1, 3):  # the trim leaves what the gateway reads: ~31 of PX4's ~340 onboard frames a second
        assert (
            speed[f"n={n}/trimmed"]["telemetry_frames_per_vehicle_s"]
            < 0.3 * speed[f"n={n}/px4-default"]["telemetry_frames_per_vehicle_s"]
        )


def test_pose_path_bench_prints_json_lines_the_renderer_takes(tmp_path: Path) -> None:
    out, records = _bench("pose_path.py", "--repeats", "20")
    seen = {(r["case"], r["metric"]) for r in records}
    for case in ("n=1", "n=10", "n=100"):
        for metric in ("decode_us_per_body", "baseline_us_per_body_decode", "ratio_frame_over_per_body"):
            assert (case, metric) in seen
    assert {("one pose", m) for m in ("to_ned_us", "yaw_us", "ingest_us", "ratio_yaw_over_generic")} <= seen
    assert all(r["bench"] == "pose_path" and r["value"] > 0 for r in records)
    (tmp_path / "pose_path.jsonl").write_text(out)
    page = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "render_performance.py"), str(tmp_path / "pose_path.jsonl")],
        check=True,
        capture_output=True,
        text=True,
        timeout=60,
    ).stdout
    assert "## pose_path" in page and "| n=100 |" in page
