"""The latest-wins pose hand-off: one wake-up pending at most, the newest pose delivered, the rest counted."""

from __future__ import annotations

import asyncio
import threading

from gateway.io.pose_slot import PoseSlot


def test_a_burst_wakes_the_loop_once_and_delivers_the_newest() -> None:
    async def scenario() -> tuple[list[tuple[bytes, str, int]], int]:
        loop = asyncio.get_running_loop()
        got: list[tuple[bytes, str, int]] = []
        slot = PoseSlot(loop, lambda p, e, n: got.append((p, e, n)))
        for i in range(500):  # the loop cannot run meanwhile: one burst between two iterations
            slot.put(i.to_bytes(2, "little"), "native")
        pending = len(loop._ready)  # type: ignore[attr-defined]
        await asyncio.sleep(0.01)
        slot.put(b"after", "json")
        await asyncio.sleep(0.01)
        return got, pending

    got, pending = asyncio.run(scenario())
    assert pending == 1  # one wake-up for the whole burst
    assert got == [((499).to_bytes(2, "little"), "native", 499), (b"after", "json", 0)]


def test_poses_from_another_thread_all_arrive_or_are_counted() -> None:
    async def scenario() -> list[tuple[bytes, str, int]]:
        loop = asyncio.get_running_loop()
        got: list[tuple[bytes, str, int]] = []
        slot = PoseSlot(loop, lambda p, e, n: got.append((p, e, n)))

        def burst() -> None:
            for i in range(2000):
                slot.put(i.to_bytes(2, "little"), "n")

        thread = threading.Thread(target=burst)
        thread.start()
        while thread.is_alive():
            await asyncio.sleep(0.001)
        await asyncio.sleep(0.01)
        return got

    got = asyncio.run(scenario())
    assert got[-1][0] == (1999).to_bytes(2, "little")
    assert len(got) + sum(n for _, _, n in got) == 2000  # delivered or counted as superseded, none lost
