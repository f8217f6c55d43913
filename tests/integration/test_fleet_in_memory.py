"""Three vehicles from one fleet core, in memory on a virtual clock: each frame filters all three in
one pass, their ticks run as one law update, and each vehicle flies (and faults) on its own."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import pytest

from gateway.config import shipped_vehicle
from gateway.control.setpoints import FleetEstimate, FleetSetpoints
from gateway.control.trajectory import Reference
from gateway.control.tuning import default_tuning
from gateway.core import GatewaySettings
from gateway.fleet import TICK_PHASES, GatewayFleet
from gateway.frame_wire import WireFrame
from gateway.supervisor import State
from mhg_geometry.rotations import FloatArray, IntArray
from stack.in_memory import StackInMemory
from vehicle_sim.link import LinkProfile
from vehicle_sim.model import preset
from vehicle_sim.sim import SimSettings, Simulation, VehicleSpec

SPACING_M = 2.0


def _fleet(count: int, controllers: tuple[str, ...] = ("mpc",), tick_phases: int = TICK_PHASES) -> StackInMemory:
    specs = [
        VehicleSpec(
            f"vehicle{i + 1}",
            preset("iris"),
            np.array([0.0, SPACING_M * i, 0.0]),
            i + 1,
            14580 + i,
            ("127.0.0.1", 14540),
        )
        for i in range(count)
    ]
    sim = Simulation(specs, SimSettings(uplink=LinkProfile(), seed=2), 0.0)
    settings = [
        GatewaySettings(
            shipped_vehicle("iris"),
            default_tuning(),
            controller=controllers[i % len(controllers)],
            target_sysid=i + 1,
            link_latency_s=0.0,
            mission_laps=1,
            mission_step_test=False,
        )
        for i in range(count)
    ]
    return StackInMemory(sim, GatewayFleet(settings, 0.0, tick_phases=tick_phases))


class _BatchSpy:
    """Wraps a law's update to record how many rows each call flew."""

    def __init__(self, s: StackInMemory) -> None:
        self.sizes: list[int] = []
        law = s.fleet.cores[0].controller.law
        update = law.update

        def spy(
            estimate: FleetEstimate,
            references: Sequence[Reference],
            now: float | FloatArray,
            rows: IntArray | None = None,
            reference_s: float | FloatArray | None = None,
        ) -> FleetSetpoints:
            self.sizes.append(law.count if rows is None else len(rows))
            return update(estimate, references, now, rows, reference_s)

        law.update = spy  # type: ignore[method-assign]


@pytest.mark.slow
def test_three_vehicles_take_off_together_tick_as_one_batch_and_each_goes_to_its_own_point() -> None:
    s = _fleet(3, tick_phases=1)
    assert s.fleet.laws == 1
    spy = _BatchSpy(s)
    s.run(2.0)
    for i in range(3):
        s.command("takeoff", vehicle=i)
    s.run(9.0)
    assert [c.supervisor.state for c in s.fleet.cores] == [State.TRACKING] * 3
    spy.sizes.clear()
    on_timer = [c.counters["ticks_on_timer"] for c in s.fleet.cores]
    targets = [np.array([0.4 * (i + 1), SPACING_M * i, -0.6]) for i in range(3)]
    for i, target in enumerate(targets):
        s.command("goto", {"position_ned_m": target.tolist(), "speed_m_s": 0.5}, vehicle=i)
    s.run(5.0)
    for i, target in enumerate(targets):
        assert np.linalg.norm(s.sim.truth(i).position_ned_m - target) < 0.02, f"vehicle {i + 1}"
    # 5 s at 16 Hz: about 80 ticks per vehicle, nearly all of them one update of all three.
    assert sum(spy.sizes) == pytest.approx(3 * 80, abs=6)
    assert spy.sizes.count(3) >= 0.95 * len(spy.sizes)
    assert [c.counters["ticks_on_timer"] for c in s.fleet.cores] == on_timer  # every tick ran on a frame
    for i in range(3):
        s.command("land", vehicle=i)
    s.run(12.0)
    assert [c.supervisor.state for c in s.fleet.cores] == [State.LANDED] * 3


@pytest.mark.slow
def test_a_frame_queues_every_due_setpoint_before_any_tick_s_bookkeeping() -> None:
    """The daemon puts each setpoint on the wire as ``streamed`` names its vehicle: by then the
    setpoint is queued, and no vehicle of the frame has booked its tick (the estimator's
    expectations, the log record), so no setpoint waits for another vehicle's bookkeeping."""
    s = _fleet(3, tick_phases=1)
    s.run(2.0)
    for i in range(3):
        s.command("takeoff", vehicle=i)
    s.run(9.0)
    receive_frame = s.fleet.receive_frame
    frames: list[tuple[list[int], list[int]]] = []  # (streamed, due) per frame that ticked

    def watched(
        frame: WireFrame,
        vehicles: IntArray,
        body_rows: IntArray,
        now: float,
        streamed: Callable[[int], None] | None = None,
    ) -> list[int]:
        before = [core.last_record for core in s.fleet.cores]
        order: list[int] = []

        def on_streamed(i: int) -> None:
            assert s.fleet.cores[i].session.has_output(), f"vehicle {i + 1}: nothing queued"
            assert [core.last_record for core in s.fleet.cores] == before, "a tick was booked before a setpoint left"
            order.append(i)
            if streamed is not None:
                streamed(i)

        sending = receive_frame(frame, vehicles, body_rows, now, on_streamed)
        booked = [i for i, core in enumerate(s.fleet.cores) if core.last_record is not before[i]]
        if booked:
            frames.append((order, booked))
        return sending

    s.fleet.receive_frame = watched  # type: ignore[method-assign]
    s.run(1.0)
    assert len(frames) == pytest.approx(16, abs=2)
    assert all(sorted(order) == booked == [0, 1, 2] for order, booked in frames)


@pytest.mark.slow
def test_a_vehicle_whose_estimate_breaks_faults_alone_and_the_others_keep_flying() -> None:
    s = _fleet(3)
    s.run(2.0)
    for i in range(3):
        s.command("takeoff", vehicle=i)
    s.run(9.0)
    broken = s.fleet.cores[1]
    broken.estimator.fleet.velocity[broken.estimator.row] = np.nan  # a filter gone bad, for this one vehicle
    s.run(0.2)
    assert broken.counters["internal_faults"] >= 1
    assert broken.supervisor.state is not State.TRACKING
    assert [s.fleet.cores[i].supervisor.state for i in (0, 2)] == [State.TRACKING] * 2
    assert all(s.fleet.cores[i].counters["internal_faults"] == 0 for i in (0, 2))


@pytest.mark.slow
def test_vehicles_on_other_laws_fly_side_by_side() -> None:
    s = _fleet(2, controllers=("mpc", "cascade"))
    assert s.fleet.laws == 2
    s.run(2.0)
    for i in range(2):
        s.command("takeoff", vehicle=i)
    s.run(10.0)
    for i in range(2):
        hover = s.fleet.cores[i].estimator.predict(s.t)
        assert hover is not None
        assert s.fleet.cores[i].supervisor.state is State.TRACKING
        assert abs(float(s.sim.truth(i).position_ned_m[2]) + 0.4) < 0.05, f"vehicle {i + 1} hovers at 0.4 m"


def _first_due(fleet: GatewayFleet, after_s: float) -> list[float]:
    """When each core's first tick after ``after_s`` falls due, on a grid of a thousandth of a period."""
    period = default_tuning().period_s
    grid = np.arange(after_s, after_s + 2 * period, period / 1000)
    return [next(float(t) for t in grid if core.tick_due(float(t))) for core in fleet.cores]


def test_a_fleet_spreads_its_ticks_over_the_period_in_evenly_spaced_phases() -> None:
    """20 vehicles: TICK_PHASES phases a twelfth of a period apart, two vehicles at most in each;
    5 vehicles: five phases, one vehicle each, so no frame runs more than the period needs."""
    period = default_tuning().period_s
    settings = [GatewaySettings(shipped_vehicle("iris"), default_tuning(), target_sysid=i + 1) for i in range(20)]
    first_due = _first_due(GatewayFleet(settings, 0.0), -period)
    phases = sorted(set(np.round(first_due, 9)))
    assert len(phases) == TICK_PHASES
    assert np.allclose(np.diff(phases), period / TICK_PHASES, atol=period / 500)
    assert max(first_due.count(p) for p in first_due) == 2
    assert len(set(np.round(_first_due(GatewayFleet(settings[:5], 0.0), -period), 9))) == 5


def test_a_stall_before_the_first_tick_does_not_pull_the_fleet_into_one_phase() -> None:
    """The daemon's start (Zenoh declarations, claims) can hold the loop past half a period before
    any tick: the late first ticks skip whole periods and keep their phases, rather than all
    restarting from the moment the loop came back."""
    period = default_tuning().period_s
    settings = [GatewaySettings(shipped_vehicle("iris"), default_tuning(), target_sysid=i + 1) for i in range(4)]
    fleet = GatewayFleet(settings, 0.0)
    stalled_to = 3.3 * period
    for core in fleet.cores:
        assert core.tick_due(stalled_to)
        core.begin_tick(stalled_to)
    after = _first_due(fleet, stalled_to)
    assert len(set(np.round(after, 9))) == 4
    assert np.allclose(np.diff(after), period / 4, atol=period / 500)
    assert min(after) >= stalled_to + 0.25 * period, "no tick sooner than a quarter period after the late one"
