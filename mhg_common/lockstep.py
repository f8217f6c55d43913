"""Lockstep sim-clock mode: every process of a simulated run on one clock that vehicle_sim steps.

On the wall clock a starved process falls behind and the stack fakes its own faults. In lockstep,
as PX4 SITL runs with its simulator, vehicle_sim (the ``Clock``) advances a step only when every
``Participant`` (mocap, gateway, the netfault proxy) has finished the previous one, and every
process takes its time from that clock: a slow machine slows the run instead. The protocol, on
Zenoh (docs/wire.md, "sim/clock"):

* ``sim/clock`` = {"k", "t", "participants", "sent"}: vehicle_sim has stepped its physics to
  ``t``, sent the datagrams due and published truth; ``sent`` counts its UDP datagrams so far.
  {"k": -1, "waiting": [...]} before the first step asks the participants to say hello.
* ``sim/clock/done/<name>`` = {"k", "sent"}: the participant has handled everything up to step
  ``k`` (its loop settled at ``t_k``: nothing ready, no timer due); ``sent`` as above. k = -1 is
  its hello, once its sockets are bound and its subscriptions declared, with "t": the time its
  clock froze at; the clock's first step is at the latest of those and its own (never back).
* A member runs step k only once it holds every other participant's done(k - 1) and has
  received every UDP datagram those (and the clock) announced to its ports: UDP and Zenoh are
  not ordered with each other, so a step's traffic is never judged missing. Zenoh samples need
  no count: each session's puts reach a subscriber in order, and a done follows its poses.
* A datagram that never comes (a full socket buffer) is waited for ``MISSING_GRACE_S`` of wall
  time, then logged, counted (``missing_datagrams``) and given up on: the run goes on. A message
  not in this form is logged, counted (``bad_clock_messages``) and ignored. The counts are logged
  when the member closes.

Time: ``SimClockLoop.time()`` follows the host's monotonic clock until the process joins (its
hello), then stands still until the first step, then is the clock's ``t``. Every asyncio
timer, sleep and timeout of the process then runs on sim time. When the clock stops (vehicle_sim
or the router gone), no time passes: nothing times out, every member holds its state, and a
warning says what it waits for every ``STALL_WARN_S`` of wall time. A participant that is shutting
down (``Participant.stopping``: the gateway landing its vehicles on SIGTERM, 20 s at most) would
then wait forever for its own shutdown's timeouts; once no step has come for ``RELEASE_AFTER_S``
since it began stopping, its time runs free from where it stood, at the host's rate, and it takes
no further step: the shutdown ends as it would on the wall clock with the vehicles gone silent.

UDP is counted by the loop itself (``create_datagram_endpoint``), keyed "<src port>><dst port>":
every member runs on one host (loopback), so ports name the sockets.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import re
import threading
import time
from collections import Counter
from collections.abc import Callable, Coroutine
from typing import Any, TypeVar, cast

import zenoh

log = logging.getLogger("lockstep")
CLOCK_KEY = "sim/clock"
DONE_PREFIX = "sim/clock/done/"
MISSING_GRACE_S = 1.0
"""Wall seconds a member waits for a datagram announced to it before giving up on it."""
STALL_WARN_S = 5.0
"""Wall seconds between warnings while a member waits for a step that does not come."""
RELEASE_AFTER_S = 5.0
"""Wall seconds a stopping participant waits for a step before its time runs free (``stopping``)."""
T = TypeVar("T")
_PORT_PAIR = re.compile(r"[0-9]{1,5}>[0-9]{1,5}")


def _checked(message: object) -> dict[str, Any]:
    """A clock or done message as docs/wire.md has it; ValueError saying what is wrong otherwise."""
    if not isinstance(message, dict) or type(message.get("k")) is not int:
        raise ValueError("not an object with an integer k")
    sent = message.get("sent", {})
    if not isinstance(sent, dict) or not all(
        isinstance(key, str) and _PORT_PAIR.fullmatch(key) and type(n) is int and n >= 0 for key, n in sent.items()
    ):
        raise ValueError('"sent" must map "<src port>><dst port>" to counts')
    t = message.get("t", 0.0)
    if isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t):
        raise ValueError(f'"t" must be a number of seconds, got {t!r}')
    participants = message.get("participants", [])
    if not isinstance(participants, list) or not all(isinstance(p, str) for p in participants):
        raise ValueError('"participants" must be a list of names')
    return message


class _CountingTransport:
    """A datagram transport that counts what it sends (everything else passes through)."""

    def __init__(self, inner: asyncio.DatagramTransport, port: int, loop: SimClockLoop) -> None:
        self._inner, self._port, self._loop = inner, port, loop

    def sendto(self, data: bytes, addr: Any = None) -> None:
        destination = addr if addr is not None else self._inner.get_extra_info("peername")
        self._loop.udp_sent[f"{self._port}>{int(destination[1])}"] += 1
        self._inner.sendto(data, addr)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


class _CountingProtocol(asyncio.DatagramProtocol):
    """Counts what a socket receives, hands it on, and tells the loop (a member may wait for it)."""

    def __init__(self, inner: asyncio.DatagramProtocol, loop: SimClockLoop) -> None:
        self.inner, self._loop = inner, loop
        self.port = 0
        self.transport: _CountingTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        raw = cast(asyncio.DatagramTransport, transport)
        self.port = int(raw.get_extra_info("sockname")[1])
        self._loop.local_ports.add(self.port)
        self.transport = _CountingTransport(raw, self.port, self._loop)
        self.inner.connection_made(cast(asyncio.DatagramTransport, self.transport))

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        self._loop.udp_received[f"{int(addr[1])}>{self.port}"] += 1
        self.inner.datagram_received(data, addr)
        self._loop.poke()

    def error_received(self, exc: Exception) -> None:
        self.inner.error_received(exc)

    def connection_lost(self, exc: Exception | None) -> None:
        self._loop.local_ports.discard(self.port)
        self.inner.connection_lost(exc)


class SimClockLoop(asyncio.SelectorEventLoop):
    """An event loop on the lockstep clock (see the module docstring); ``name`` is the member's."""

    def __init__(self, name: str) -> None:
        super().__init__()
        self.name = name
        # A timer fires only once the clock is past it, never "within resolution" of it: a timer
        # a float ulp after a step's time would otherwise fire, find its owner's `now >= due`
        # false, be set again, and spin the loop with the clock stopped.
        self._clock_resolution = 0.0
        self._sim_s: float | None = None
        self.udp_sent: Counter[str] = Counter()
        self.udp_received: Counter[str] = Counter()
        self.local_ports: set[int] = set()
        self.counters: Counter[str] = Counter()
        self._pokes: list[Callable[[], None]] = []
        self._free_from: tuple[float, float] | None = None
        """(time, the host's monotonic time) when the loop began to run free (``run_free``)."""

    def time(self) -> float:
        """Sim time once the clock has stepped, the host's monotonic clock before; once running
        free, on from where it stood at the host's rate."""
        if self._free_from is not None:
            start, host = self._free_from
            return start + (super().time() - host)
        return super().time() if self._sim_s is None else self._sim_s

    @property
    def running_free(self) -> bool:
        """Whether the loop has left the lockstep clock (``run_free``)."""
        return self._free_from is not None

    def run_free(self) -> None:
        """Leave the lockstep clock for good: time runs on from now at the host's rate."""
        if self._free_from is None:
            self._free_from = (self.time(), super().time())

    def set_time(self, t: float) -> None:
        """Move the clock to ``t`` (ValueError if that is back in time, or the loop runs free)."""
        if self._free_from is not None:
            raise ValueError("lockstep time may not be set once the loop runs free")
        if t < self.time():
            raise ValueError(f"lockstep time may not step back: {t} < {self.time()}")
        self._sim_s = t

    def freeze(self) -> None:
        """Stop following the host: time stands still until the next ``set_time``."""
        self._sim_s = self.time()

    def settled(self) -> bool:
        """Nothing is runnable at the current time: no callback ready, no live timer due.

        Reads asyncio's own queues (``_ready``, ``_scheduled``), which every CPython since 3.4 keeps."""
        ready = cast(Any, self)._ready
        if ready:
            return False
        now = self.time()
        return all(h.cancelled() or h.when() >= now for h in cast(Any, self)._scheduled)

    def on_datagram(self, callback: Callable[[], None]) -> None:
        """Call ``callback`` on the loop after each datagram a counted socket receives."""
        self._pokes.append(callback)

    def poke(self) -> None:
        """A counted datagram arrived."""
        for callback in self._pokes:
            callback()

    async def create_datagram_endpoint(  # type: ignore[override]
        self, protocol_factory: Callable[[], asyncio.DatagramProtocol], *args: Any, **kwargs: Any
    ) -> tuple[asyncio.DatagramTransport, asyncio.DatagramProtocol]:
        """As asyncio's, with every datagram in and out counted for the lockstep."""
        _, counting = await super().create_datagram_endpoint(
            lambda: _CountingProtocol(protocol_factory(), self), *args, **kwargs
        )
        assert isinstance(counting, _CountingProtocol)
        return cast(asyncio.DatagramTransport, counting.transport), counting.inner


def run(main: Coroutine[Any, Any, T], lockstep_name: str | None) -> T:
    """``asyncio.run(main)``, on a ``SimClockLoop`` named ``lockstep_name`` when given."""
    if lockstep_name is None:
        return asyncio.run(main)
    with asyncio.Runner(loop_factory=lambda: SimClockLoop(lockstep_name)) as runner:
        return runner.run(main)


def _block_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """A publisher that never drops (a lost step message would stop the clock)."""
    return session.declare_publisher(
        key,
        encoding=zenoh.Encoding.APPLICATION_JSON,
        congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
    )


class _Member:
    """What the clock and a participant share: peers' done messages and the inputs check."""

    def __init__(self, loop: SimClockLoop, session: zenoh.Session) -> None:
        self.loop = loop
        self.peers: dict[str, dict[str, Any]] = {}
        self._waiting_since: float | None = None
        self._warned_at = 0.0
        self._subscribers = [session.declare_subscriber(DONE_PREFIX + "*", self._handing_over(self._on_done))]
        self._watchdog = threading.Event()
        self.closed = False
        threading.Thread(target=self._tick_watchdog, name="lockstep watchdog", daemon=True).start()
        loop.on_datagram(self.poll)

    def _handing_over(self, handler: Callable[[dict[str, Any]], None]) -> Callable[[zenoh.Sample], None]:
        def callback(sample: zenoh.Sample) -> None:
            try:
                message = _checked(json.loads(sample.payload.to_bytes()))
            except (ValueError, UnicodeDecodeError, RecursionError) as err:
                self.loop.counters["bad_clock_messages"] += 1
                log.warning("lockstep: bad message on %s: %s", sample.key_expr, err)
                return
            message["_from"] = str(sample.key_expr).removeprefix(DONE_PREFIX)
            self.loop.call_soon_threadsafe(handler, message)

        return callback

    def _on_done(self, message: dict[str, Any]) -> None:
        name = message["_from"]
        if name != self.loop.name:
            old = self.peers.get(name)
            if old is None or message["k"] >= old["k"]:
                self.peers[name] = message
        self.poll()

    def poll(self) -> None:
        """Re-check whether the next step can run (on any news)."""

    def _tick_watchdog(self) -> None:
        while not self._watchdog.wait(0.25):
            try:
                self.loop.call_soon_threadsafe(self._check_stall)
            except RuntimeError:  # the loop is closed: nothing is left to watch
                return

    def _check_stall(self) -> None:
        if self._waiting_since is not None:
            self.poll()

    def inputs_missing(self, k: int, participants: list[str], sent: dict[str, int]) -> str | None:
        """What step ``k`` still waits for (None: nothing): a peer's done(k-1), or announced datagrams."""
        needed = dict(sent)
        for name in participants:
            if name == self.loop.name:
                continue
            peer = self.peers.get(name)
            if peer is None or peer["k"] < k - 1:
                return self._waiting(f"{name}'s step {k - 1}", give_up=False)
            needed.update(peer.get("sent", {}))
        short = {
            key: n - self.loop.udp_received[key]
            for key, n in needed.items()
            if int(key.partition(">")[2]) in self.loop.local_ports and self.loop.udp_received[key] < n
        }
        if short:
            if self._waiting(f"datagrams {short}", give_up=True) is None:
                for key, missing in short.items():
                    self.loop.udp_received[key] += missing
                    self.loop.counters["missing_datagrams"] += missing
                return None
            return "datagrams"
        self._waiting_since = None
        return None

    def _waiting(self, what: str, give_up: bool) -> str | None:
        now = time.monotonic()
        if self._waiting_since is None:
            self._waiting_since, self._warned_at = now, now
        waited = now - self._waiting_since
        if give_up and waited > MISSING_GRACE_S:
            name = self.loop.name
            log.warning("lockstep %s: %s announced but not received after %.1f s: going on", name, what, waited)
            self._waiting_since = None
            return None
        if now - self._warned_at > STALL_WARN_S:
            log.warning("lockstep %s: waiting %.0f s for %s (the clock stands still)", self.loop.name, waited, what)
            self._warned_at = now
        return what

    def close(self) -> None:
        """Stop the watchdog, undeclare (the session itself is the caller's), log what was counted;
        a step still queued on the loop then reports nothing (the session may be closed next)."""
        self.closed = True
        if self.loop.counters:
            log.warning("lockstep %s: %s", self.loop.name, dict(self.loop.counters))
        self._watchdog.set()
        for subscriber in self._subscribers:
            subscriber.undeclare()


class Participant(_Member):
    """A process that runs on vehicle_sim's clock: steps when told, reports when settled."""

    def __init__(self, loop: SimClockLoop, session: zenoh.Session) -> None:
        super().__init__(loop, session)
        self._publisher = _block_publisher(session, DONE_PREFIX + loop.name)
        self._pending: dict[str, Any] | None = None
        self._settling = False
        self._started = False
        self._stepped_at = time.monotonic()
        """The host's monotonic time of the last step taken (or of the hello)."""
        self._stopping_since: float | None = None
        loop.freeze()  # from here until the clock's first step
        self._subscribers.append(session.declare_subscriber(CLOCK_KEY, self._handing_over(self._on_clock)))
        self._hello()

    def _hello(self) -> None:
        self._say({"k": -1, "t": self.loop.time(), "sent": {}})

    def _say(self, message: dict[str, Any]) -> None:
        if not self.closed:
            self._publisher.put(json.dumps(message))

    def _on_clock(self, message: dict[str, Any]) -> None:
        if message["k"] < 0:
            if not self._started:
                self._hello()
            return
        self._started = True
        self._pending = message
        self.poll()

    def stopping(self) -> None:
        """The process has begun to shut down: should no step come for RELEASE_AFTER_S of wall time
        from now on, its time runs free (see the module docstring). Repeated calls change nothing."""
        if self._stopping_since is None:
            self._stopping_since = time.monotonic()

    def _check_stall(self) -> None:
        super()._check_stall()
        if self._stopping_since is None or self.loop.running_free:
            return
        stood = time.monotonic() - max(self._stopping_since, self._stepped_at)
        if stood > RELEASE_AFTER_S:
            log.warning(
                "lockstep %s: no step for %.1f s while shutting down (the clock's source gone?): time runs "
                "free from %.3f s at the host's rate",
                self.loop.name,
                stood,
                self.loop.time(),
            )
            self.loop.counters["released_while_stopping"] += 1
            self._pending = None
            self.loop.run_free()

    def poll(self) -> None:
        message = self._pending
        if message is None or self._settling or self.loop.running_free:
            return
        k = message["k"]
        if self.inputs_missing(k, list(message.get("participants", [])), dict(message.get("sent", {}))):
            return
        self._pending = None
        self._stepped_at = time.monotonic()
        self.loop.set_time(float(message["t"]))
        self._settling = True
        self.loop.call_soon(self._settle, k)

    def _settle(self, k: int) -> None:
        if not self.loop.settled():
            self.loop.call_soon(self._settle, k)
            return
        self._settling = False
        self._say({"k": k, "sent": dict(self.loop.udp_sent)})


class Clock(_Member):
    """vehicle_sim's side: waits for every participant, then hands out the next step's time."""

    def __init__(self, loop: SimClockLoop, session: zenoh.Session, participants: list[str], step_s: float) -> None:
        if not participants or not 0.0 < step_s <= 0.1:
            raise ValueError(f"a lockstep clock needs participants and a step in (0, 0.1] s: {participants}, {step_s}")
        super().__init__(loop, session)
        self.participants, self.step_s = list(participants), step_s
        self._publisher = _block_publisher(session, CLOCK_KEY)
        self._news = asyncio.Event()
        self.k = -1
        self._t0 = 0.0

    def poll(self) -> None:
        self._news.set()

    async def start(self, stop: asyncio.Event) -> bool:
        """Ask for hellos until every participant has said one (False if stopped first)."""
        log.info("lockstep clock: waiting for %s", ", ".join(self.participants))
        while not stop.is_set():
            missing = [p for p in self.participants if p not in self.peers]
            if not missing:
                self.loop.freeze()
                self._t0 = max([self.loop.time()] + [float(self.peers[p].get("t", 0.0)) for p in self.participants])
                log.info("lockstep clock: every participant is here; stepping every %.4f s", self.step_s)
                return True
            self._publisher.put(json.dumps({"k": -1, "waiting": missing}))
            await self._next_news(stop, 0.2)  # the loop still follows the host here
        return False

    async def next_step(self, stop: asyncio.Event) -> float | None:
        """Wait until step k + 1 may run, move the loop's time to it and return it (None if stopped)."""
        k = self.k + 1
        while self.inputs_missing(k, self.participants, {}) is not None:
            if stop.is_set():
                return None
            await self._next_news(stop, None)
        if stop.is_set():
            return None
        self.k = k
        t = self._t0 + k * self.step_s
        self.loop.set_time(t)
        return t

    def stepped(self) -> None:
        """Step k is out (physics, datagrams, truth): announce it."""
        if self.closed:
            return
        self._publisher.put(
            json.dumps({"k": self.k, "t": self.loop.time(), "participants": self.participants,
                        "sent": dict(self.loop.udp_sent)})
        )  # fmt: skip

    async def _next_news(self, stop: asyncio.Event, timeout_s: float | None) -> None:
        self._news.clear()
        waiters = {asyncio.ensure_future(self._news.wait()), asyncio.ensure_future(stop.wait())}
        try:
            await asyncio.wait(waiters, timeout=timeout_s, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for waiter in waiters:
                waiter.cancel()


def join(session: zenoh.Session) -> Participant | None:
    """The running loop's participant, if it is a ``SimClockLoop`` (None on the wall clock)."""
    loop = asyncio.get_running_loop()
    return Participant(loop, session) if isinstance(loop, SimClockLoop) else None
