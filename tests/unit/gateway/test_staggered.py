"""A fleet's periodic chores come round a slice at a time, each vehicle once a period."""

from __future__ import annotations

import itertools
import math
from collections import Counter

import pytest

from gateway.io.daemon import STATUSES_PER_S_MAX, status_period_s
from gateway.staggered import Staggered


def _run(ring: Staggered, times: list[float]) -> list[tuple[float, list[int]]]:
    return [(t, due) for t in times if (due := ring.due(t))]


def test_every_item_comes_round_once_a_period_in_evenly_spaced_slices() -> None:
    ring = Staggered(25, 0.1, 0.0, slots=10)
    times = [i * 0.001 for i in range(1000)]  # 1 s, a wake-up every ms
    rounds = _run(ring, times)
    assert len(rounds) == 100  # 10 slots a period, 10 periods
    assert max(len(due) for _, due in rounds) == 3  # 25 items over 10 slots: 2 or 3 each
    seen = Counter(i for _, due in rounds for i in due)
    assert set(seen) == set(range(25)) and set(seen.values()) == {10}
    gaps = [b - a for (a, _), (b, _) in itertools.pairwise(rounds)]
    assert all(math.isclose(g, 0.01, abs_tol=0.0011) for g in gaps)


def test_fewer_items_than_slots_get_a_slot_each() -> None:
    ring = Staggered(3, 0.3, 0.0, slots=10)
    assert [ring.due(t) for t in (0.0, 0.05, 0.1, 0.2, 0.3)] == [[0], [], [1], [2], [0]]


def test_after_a_stall_each_item_is_done_once_and_the_schedule_restarts_from_now() -> None:
    ring = Staggered(20, 0.1, 0.0, slots=10)
    assert ring.due(0.0) == [0, 1]
    assert sorted(ring.due(5.0)) == list(range(20))  # 50 periods late: once each, not 50 times
    assert ring.next_s == pytest.approx(5.01)
    assert ring.due(5.005) == []


def test_no_items_is_never_due_and_bad_periods_are_refused() -> None:
    assert Staggered(0, 0.1, 0.0).next_s == math.inf
    assert Staggered(0, 0.1, 0.0).due(10.0) == []
    with pytest.raises(ValueError, match="period"):
        Staggered(3, 0.0, 0.0)
    ring = Staggered(4, 0.1, 0.0)
    with pytest.raises(ValueError, match="period"):
        ring.set_period(-1.0)
    ring.due(0.0)
    ring.set_period(1.0)  # from the next slot on: 4 slots of 0.25 s
    assert ring.next_s == pytest.approx(0.025)
    ring.due(0.025)
    assert ring.next_s == pytest.approx(0.275)


def test_a_fleets_statuses_stay_within_the_process_budget() -> None:
    """status_hz holds for a small fleet; a large one is slowed so the whole fleet stays in budget."""
    assert status_period_s(10.0, 1) == pytest.approx(0.1)
    assert status_period_s(10.0, 20) == pytest.approx(0.1)
    assert status_period_s(10.0, 100) == pytest.approx(0.5)  # 2 Hz each
    for vehicles in (1, 7, 20, 21, 64, 100, 256):
        per_s = vehicles / status_period_s(10.0, vehicles)
        assert per_s <= STATUSES_PER_S_MAX + 1e-9
    assert status_period_s(0.5, 100) == pytest.approx(2.0)  # a slower status_hz is kept
