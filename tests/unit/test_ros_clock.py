"""mhg_common.ros_clock: the tightest bracket wins, and the offset is held between refreshes."""

from __future__ import annotations

from collections.abc import Iterator

from mhg_common.ros_clock import RosClock


def _reads(values: list[int]) -> Iterator[int]:
    yield from values


def test_the_tightest_bracket_of_three_reads_gives_the_offset_and_it_is_held_for_a_refresh() -> None:
    # monotonic reads: "now", then (before, after) per bracket; the middle bracket is 10 ns wide.
    mono = _reads([0, 100, 5_000, 6_000, 6_010, 7_000, 9_000, 500_000_000, 1_000_000_001, 1_000_000_002, 1_000_000_004,
                   1_000_000_005, 1_000_000_009, 1_000_000_010, 1_000_000_020])  # fmt: skip
    wall = _reads([50_000_000_000, 60_000_006_000, 70_000_000_000, 80_000_000_000, 80_000_000_000, 80_000_000_000])
    clock = RosClock(1.0, lambda: next(wall), lambda: next(mono))
    assert clock.offset_ns() == 60_000_006_000 - 6_005
    assert clock.offset_ns() == 60_000_006_000 - 6_005  # 0.5 s later: held
    assert clock.offset_ns() == 80_000_000_000 - 1_000_000_003  # 1 s later: measured again (first tightest)
