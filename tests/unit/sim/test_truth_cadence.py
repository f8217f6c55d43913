"""vehicle_sim publishes sim/truth once a period of simulated time, as each step is taken, never a step twice."""

from __future__ import annotations

from vehicle_sim.io.runner import TruthCadence

DT = 1.0 / 400  # vehicle_sim's physics step


def _published(cadence: TruthCadence, states: list[float]) -> list[float]:
    return [s for s in states if cadence.due(s)]


def test_truth_is_the_state_of_every_other_step_at_200_hz() -> None:
    steps = [0.1 + k * DT for k in range(9)]  # a run starts at any instant of the loop's clock
    assert _published(TruthCadence(0.005), steps) == steps[::2]


def test_no_step_is_published_twice() -> None:
    """The loop woken again before the next physics step has the same state: nothing goes out."""
    cadence = TruthCadence(0.005)
    assert cadence.due(1.0)
    assert not cadence.due(1.0)
    assert cadence.due(1.005)
    assert not cadence.due(1.005)


def test_a_rate_between_steps_keeps_its_average() -> None:
    """300 Hz on 400 Hz steps: some periods hold one step, some two, on average 300 a second."""
    steps = [k * DT for k in range(4001)]  # 10 s
    assert len(_published(TruthCadence(1.0 / 300), steps)) == 3001


def test_after_a_lag_the_schedule_restarts_from_the_present_without_a_burst() -> None:
    """Behind real time the physics takes many steps at once; only the newest state is there."""
    cadence = TruthCadence(0.005)
    assert cadence.due(0.0)
    assert cadence.due(0.05)  # 50 ms of steps in one go: one truth, of the newest
    assert not cadence.due(0.05 + DT)
    assert cadence.due(0.05 + 2 * DT)
