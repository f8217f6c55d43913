"""The collector's pauses are counted, and freezing takes startup's objects out of full collections."""

from __future__ import annotations

import gc
from collections.abc import Iterator

import pytest

from mhg_common.gc_pauses import GcPauses, freeze_startup


@pytest.fixture
def unfrozen() -> Iterator[None]:
    """Whatever a test froze goes back to the collector afterwards."""
    yield
    gc.unfreeze()


def test_every_collection_is_counted_by_generation() -> None:
    pauses = GcPauses().install()
    try:
        gc.collect(0)
        gc.collect(2)
    finally:
        pauses.uninstall()
    gc.collect(2)  # after uninstall: not counted
    assert pauses.collections[0] >= 1
    assert pauses.collections[2] == 1
    assert pauses.seconds[2] > 0.0
    assert pauses.longest_s >= pauses.seconds[2]
    report = pauses.to_json()
    assert report["collections"] == pauses.collections
    assert report["longest_s"] == round(pauses.longest_s, 6)


def test_a_frozen_startup_leaves_a_full_collection_only_what_came_after(unfrozen: None) -> None:
    startup = [[i] for i in range(20_000)]  # what a daemon builds before it flies
    frozen = freeze_startup()
    assert frozen >= len(startup)
    assert frozen == gc.get_freeze_count()
    tracked = len(gc.get_objects())
    assert tracked < frozen  # the collector's generations no longer hold startup's objects
    made_later = [[i] for i in range(1000)]
    assert len(gc.get_objects()) >= tracked + len(made_later)
