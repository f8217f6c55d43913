"""Lockstep sim-clock mode (mhg_common/lockstep.py): the loop's time, its timers, its settling,
its UDP counts, and a participant's side of the protocol over a recording stand-in for Zenoh."""

from __future__ import annotations

import asyncio
import json
import socket
import time
from collections.abc import Callable, Coroutine
from dataclasses import dataclass, field
from typing import Any

import pytest

from mhg_common import lockstep
from mhg_common.lockstep import CLOCK_KEY, DONE_PREFIX, Participant, SimClockLoop


def _on_loop(body: Callable[[SimClockLoop], Coroutine[Any, Any, None]], name: str = "gateway") -> None:
    loop = SimClockLoop(name)
    try:
        loop.run_until_complete(body(loop))
    finally:
        loop.close()


async def _turns() -> None:
    """A few loop iterations (a timer made due runs in the iteration after the one that saw it)."""
    for _ in range(3):
        await asyncio.sleep(0)


async def _idle(loop: SimClockLoop, seconds: float = 0.05) -> None:
    """Leave the loop idle for ``seconds`` of wall time (a sleeping thread, not a spinning task)."""
    await loop.run_in_executor(None, time.sleep, seconds)


def test_time_follows_the_host_until_frozen_then_only_moves_forward() -> None:
    async def body(loop: SimClockLoop) -> None:
        first = loop.time()
        await asyncio.sleep(0.01)  # still the host's clock: a real sleep ends
        assert loop.time() > first
        loop.freeze()
        frozen = loop.time()
        assert loop.time() == frozen
        loop.set_time(frozen + 1.0)
        assert loop.time() == frozen + 1.0
        with pytest.raises(ValueError, match="step back"):
            loop.set_time(frozen)

    _on_loop(body)


def test_a_timer_fires_only_once_the_clock_is_past_it_and_settled_says_when_nothing_is_due() -> None:
    async def body(loop: SimClockLoop) -> None:
        loop.freeze()
        now = loop.time()
        fired: list[float] = []
        loop.call_at(now + 0.01, lambda: fired.append(loop.time()))
        loop.call_at(now + 1e-12, lambda: fired.append(-1.0))  # an ulp-close timer is not due at `now`
        await _turns()
        assert fired == [] and loop.settled()
        loop.set_time(now + 0.005)
        await _turns()
        assert fired == [-1.0]
        assert loop.settled()  # the 10 ms timer is still ahead
        loop.set_time(now + 0.01)
        await _turns()
        assert fired == [-1.0] and loop.settled()  # exactly at its time: due only once the clock is past it
        loop.set_time(now + 0.015)
        assert not loop.settled()
        await _turns()
        assert fired == [-1.0, now + 0.015]

    _on_loop(body)


class _Sink(asyncio.DatagramProtocol):
    def __init__(self) -> None:
        self.got: list[bytes] = []

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.got.append(data)


def test_datagrams_in_and_out_are_counted_by_port_pair() -> None:
    async def body(loop: SimClockLoop) -> None:
        a_transport, _ = await loop.create_datagram_endpoint(_Sink, local_addr=("127.0.0.1", 0))
        b_transport, b = await loop.create_datagram_endpoint(_Sink, local_addr=("127.0.0.1", 0))
        a_port, b_port = a_transport.get_extra_info("sockname")[1], b_transport.get_extra_info("sockname")[1]
        for _ in range(3):
            a_transport.sendto(b"x", ("127.0.0.1", b_port))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger:
            stranger.sendto(b"y", ("127.0.0.1", b_port))
            stranger_port = stranger.getsockname()[1]
            for _ in range(200):
                if len(cast_sink(b).got) == 4:
                    break
                await asyncio.sleep(0)
        assert loop.udp_sent == {f"{a_port}>{b_port}": 3}
        assert loop.udp_received == {f"{a_port}>{b_port}": 3, f"{stranger_port}>{b_port}": 1}
        assert {a_port, b_port} <= loop.local_ports
        a_transport.close()
        b_transport.close()

    _on_loop(body)


def cast_sink(protocol: asyncio.DatagramProtocol) -> _Sink:
    assert isinstance(protocol, _Sink)
    return protocol


@dataclass
class _Sample:
    key_expr: str
    body: bytes

    @property
    def payload(self) -> _Sample:
        return self

    def to_bytes(self) -> bytes:
        return self.body


@dataclass
class _Publisher:
    key: str
    puts: list[dict[str, Any]]

    def put(self, payload: str) -> None:
        self.puts.append({"key": self.key, **json.loads(payload)})


@dataclass
class _Session:
    """What Participant uses of a zenoh.Session, recording puts and handing samples to callbacks."""

    puts: list[dict[str, Any]] = field(default_factory=list)
    callbacks: dict[str, Callable[[Any], None]] = field(default_factory=dict)

    def declare_subscriber(self, key: str, callback: Callable[[Any], None]) -> Any:
        self.callbacks[key] = callback
        return self

    def declare_publisher(self, key: str, **_kwargs: Any) -> _Publisher:
        return _Publisher(key, self.puts)

    def undeclare(self) -> None:
        pass

    def deliver(self, key: str, message: dict[str, Any]) -> None:
        pattern = CLOCK_KEY if key == CLOCK_KEY else DONE_PREFIX + "*"
        self.callbacks[pattern](_Sample(key, json.dumps(message).encode()))


def test_a_participant_steps_only_with_its_peers_done_and_the_datagrams_announced_to_it() -> None:
    async def body(loop: SimClockLoop) -> None:
        session = _Session()
        transport, sink = await loop.create_datagram_endpoint(_Sink, local_addr=("127.0.0.1", 0))
        port = transport.get_extra_info("sockname")[1]
        member = Participant(loop, session)  # type: ignore[arg-type]
        hello = session.puts[-1]
        assert hello["key"] == DONE_PREFIX + "gateway" and hello["k"] == -1
        t0 = loop.time() + 1.0

        peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        peer.bind(("127.0.0.1", 0))
        peer_port = peer.getsockname()[1]
        session.deliver(CLOCK_KEY, {"k": 0, "t": t0, "participants": ["gateway", "netfault"], "sent": {}})
        await _idle(loop)
        assert loop.time() < t0 and len(session.puts) == 1  # netfault has not said hello
        session.deliver(DONE_PREFIX + "netfault", {"k": -1, "t": 0.0, "sent": {f"{peer_port}>{port}": 1}})
        await _idle(loop)
        assert loop.time() < t0  # one datagram announced to this port has not come
        with peer:
            peer.sendto(b"z", ("127.0.0.1", port))
            await _idle(loop, 0.2)
        assert loop.time() == t0 and cast_sink(sink).got == [b"z"]
        assert session.puts[-1] == {"key": DONE_PREFIX + "gateway", "k": 0, "sent": {}}
        member.close()
        transport.close()

    _on_loop(body)


@pytest.mark.parametrize(
    "payload",
    [b"not json", b"[1]", b'{"k": "7"}', b'{"k": 1, "sent": {"a>b": 1}}', b'{"k": 1, "sent": {"1>2": -1}}',
     b'{"k": 1, "t": "soon"}', b'{"k": 1, "participants": [3]}', b"[" * 100_000],
)  # fmt: skip
def test_a_malformed_step_message_is_counted_and_ignored(payload: bytes) -> None:
    async def body(loop: SimClockLoop) -> None:
        session = _Session()
        member = Participant(loop, session)  # type: ignore[arg-type]
        frozen = loop.time()
        session.callbacks[CLOCK_KEY](_Sample(CLOCK_KEY, payload))
        await _idle(loop)
        assert loop.counters["bad_clock_messages"] == 1 and loop.time() == frozen
        member.close()

    _on_loop(body)


def test_a_step_still_queued_when_the_member_closes_reports_nothing() -> None:
    """The gateway closes its Zenoh session right after its member: a _settle still queued on the
    loop must not put on it (CI-like runs logged 'session closed' tracebacks at shutdown)."""

    async def body(loop: SimClockLoop) -> None:
        session = _Session()
        member = Participant(loop, session)  # type: ignore[arg-type]
        hellos = len(session.puts)
        session.deliver(CLOCK_KEY, {"k": 0, "t": loop.time() + 1.0, "participants": ["gateway"], "sent": {}})
        member.close()  # before the loop has run the queued step
        await _idle(loop)
        assert len(session.puts) == hellos

    _on_loop(body)


def test_a_stopping_participant_whose_clock_is_gone_runs_free_and_its_timeouts_elapse(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The gateway lands its vehicles on SIGTERM, 20 s at most on its loop's clock. With vehicle_sim
    gone that clock stands still: without a release its shutdown would wait forever. Stopping,
    after RELEASE_AFTER_S of wall time with no step, time runs on from where it stood; before
    that, and in a participant not stopping, it stands still."""
    monkeypatch.setattr(lockstep, "RELEASE_AFTER_S", 0.3)

    async def body(loop: SimClockLoop) -> None:
        session = _Session()
        member = Participant(loop, session)  # type: ignore[arg-type]
        t0 = loop.time() + 1.0
        session.deliver(CLOCK_KEY, {"k": 0, "t": t0, "participants": ["gateway"], "sent": {}})
        await _idle(loop)
        assert loop.time() == t0
        await _idle(loop, 0.5)
        assert loop.time() == t0 and not loop.running_free  # not stopping: it waits, as every member does
        member.stopping()
        fired: list[float] = []
        loop.call_at(t0 + 0.2, lambda: fired.append(loop.time()))
        await _idle(loop, 0.1)
        assert loop.time() == t0 and not fired  # stopping, but not yet stood still long enough
        await _idle(loop, 0.7)
        assert loop.running_free and loop.counters["released_while_stopping"] == 1
        assert loop.time() > t0 + 0.2 and fired  # the shutdown's timer ran out
        hellos = len(session.puts)
        session.deliver(CLOCK_KEY, {"k": 1, "t": t0 + 0.01, "participants": ["gateway"], "sent": {}})
        await _idle(loop)
        assert len(session.puts) == hellos  # a late step is not taken: the loop has left the lockstep
        with pytest.raises(ValueError, match="runs free"):
            loop.set_time(loop.time() + 1.0)
        member.close()

    _on_loop(body)
