"""The latest-wins pose hand-off: one wake-up pending at most, the newest pose delivered, the rest counted."""

from __future__ import annotations

import asyncio
import threading

import numpy as np

from gateway.frame_wire import FRAME_ENCODING, bodies_key
from gateway.io.pose_slot import PoseSlot
from mocap.frame import MocapFrame
from mocap.frame_wire import encode_frame
from mocap.frames import WorldFrame


def _frame(names: tuple[str, ...]) -> MocapFrame:
    n = len(names)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    return MocapFrame(0, 1, WorldFrame.Z_UP, names, np.zeros((n, 3)), q, np.ones(n, bool), np.ones(n, np.uint8))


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


def test_a_keyed_slot_keeps_the_newest_sample_of_each_key_in_first_arrival_order() -> None:
    async def scenario() -> list[tuple[bytes, str, int]]:
        loop = asyncio.get_running_loop()
        got: list[tuple[bytes, str, int]] = []
        slot = PoseSlot(loop, lambda p, e, n: got.append((p, e, n)), key=lambda p, _e: p[:1])
        for payload in (b"a1", b"b1", b"a2", b"a3", b"c1", b"b2"):  # one burst
            slot.put(payload, "frame")
        await asyncio.sleep(0.01)
        return got

    assert asyncio.run(scenario()) == [(b"a3", "frame", 2), (b"b2", "frame", 1), (b"c1", "frame", 0)]


def test_the_frame_key_is_the_set_of_bodies_a_native_frame_carries() -> None:
    one = encode_frame(_frame(("cf1",)))
    assert bodies_key(one, FRAME_ENCODING) == b"cf1".ljust(20, b"\0")
    assert bodies_key(encode_frame(_frame(("cf1", "cf2"))), FRAME_ENCODING) != bodies_key(one, FRAME_ENCODING)
    assert bodies_key(one[:-1], FRAME_ENCODING) is None and bodies_key(one, "application/cdr") is None
