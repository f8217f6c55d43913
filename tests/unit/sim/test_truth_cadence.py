"""vehicle_sim publishes sim/truth once a period, never the same physics step twice."""

from __future__ import annotations

import math

from vehicle_sim.io.runner import TruthCadence


def test_truth_is_published_once_a_period_on_time() -> None:
    cadence = TruthCadence(0.005, 0.0)
    published = [t for t in (0.0, 0.0025, 0.005, 0.0075, 0.01) if cadence.due(t, t)]
    assert published == [0.0, 0.005, 0.01]
    assert cadence.wake_s(0.01) == 0.015


def test_behind_real_time_no_step_is_published_twice_and_no_wake_spins() -> None:
    """A loop woken late: the truth is due, but once the state it has is sent, the next one
    waits for a newer physics step, not for a timer already past (which woke the loop at once)."""
    cadence = TruthCadence(0.005, 0.0)
    assert cadence.due(0.030, 0.030)  # 30 ms late: the state of 30 ms goes out
    assert not cadence.due(0.0301, 0.030)  # woken again, no step since: nothing
    assert cadence.wake_s(0.0301) == math.inf  # the simulation's timer wakes the loop instead
    assert cadence.due(0.0326, 0.0325)  # the next physics step: catching up, at most a period behind
    assert cadence.next_s >= 0.0326 - 0.005


def test_truth_waits_for_its_period_even_when_the_state_is_new() -> None:
    cadence = TruthCadence(0.005, 0.0)
    assert cadence.due(0.0, 0.0)
    assert not cadence.due(0.0025, 0.0025)
    assert cadence.wake_s(0.0025) == 0.005
