"""The real-time vehicle_sim process: the Simulation core on UDP sockets and Zenoh.

Composition root. Per vehicle and link a UDP socket bound to the PX4 SITL port; datagrams go
into the core stamped with the loop's clock. One task steps the core in real time (physics at
400 Hz, batched per wake-up), sends what it has to send, and publishes every vehicle's ground
truth in one message per tick on ``sim/truth`` (docs/wire.md); with ``lockstep`` it is instead the run's clock
(mhg_common/lockstep.py) and steps only when every participant has finished the last step. A
Zenoh queryable ``sim/<vehicle>/link`` reports the link counters and, given a JSON body, changes a live link's profile.
SIGTERM/SIGINT stop it cleanly; a bad datagram never raises out of the core.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import json
import logging
import math
import signal
import struct
import threading
import time
from dataclasses import dataclass, fields
from typing import Any, cast

import numpy as np
import zenoh

from mhg_common.gc_pauses import GcPauses, freeze_startup
from mhg_common.lockstep import Clock, SimClockLoop
from mhg_common.mavlink_signing import timestamp_10us
from mhg_common.zenoh_access import zenoh_entries
from vehicle_sim.config import SimProcessConfig, ZenohSettings
from vehicle_sim.io.metrics import SimMetrics, serve
from vehicle_sim.link import LinkProfile
from vehicle_sim.sim import GCS_LINK, OFFBOARD_LINK, Simulation

log = logging.getLogger("vehicle_sim")
TRUTH_KEY = "sim/truth"
STATE_TIME_TOLERANCE_S = 1e-9
"""Physics step times are sums of floats: a truth instant within this of a step is that step's."""
TRUTH_HEADER = struct.Struct("<BBHIq")
TRUTH_RECORD = np.dtype([("name", "S20"), ("flags", "u1"), ("reserved", "u1", (3,)), ("state", "<f8", (18,))])
TRUTH_ENCODING = "application/octet-stream;mpc-hil-gateway/truth-frame-v1"
MAX_WAKE_S = 0.002


def signing_clock_10us() -> int:
    """MAVLink 2 signing time: 10 us units since 2015-01-01 UTC (the wall clock, read here only)."""
    return timestamp_10us(time.time())


class TruthEncoder:
    """sim/truth (docs/wire.md): every vehicle's truth in one message per tick, its records
    allocated once (the names never change)."""

    def __init__(self, names: list[str]) -> None:
        self._records = np.zeros(len(names), dtype=TRUTH_RECORD)
        self._records["name"] = [n.encode() for n in names]  # vehicle<N>: at most 13 bytes
        self._count = len(names)

    def encode(self, seq: int, sim: Simulation) -> bytes:
        """The frame for the simulation's state now."""
        flags, state = sim.fleet_truth()
        self._records["flags"] = flags
        self._records["state"] = state
        header = TRUTH_HEADER.pack(1, 0, self._count, seq % 2**32, round(sim.time_s * 1e9))
        return header + self._records.tobytes()


@dataclass
class TruthCadence:
    """Which physics steps sim/truth publishes: one per period of simulated time, each as soon
    as the step is taken, never a step twice.

    Keyed on the state's time, not the loop's: the truth leaves right after the physics step
    that reaches its instant. Keyed on the loop's clock, it left at a phase of its own, carrying
    the last step's state up to one physics step (2.5 ms) old, a constant of the run that every
    capture's latency carried; and behind real time a truth already due woke the loop again and
    again to publish the same step (the mocap source counted 96 and 864 such
    ``truth_not_increasing`` frames in two hovers of 32 vehicles). After a lag longer than a
    period the schedule restarts from the present: only the newest state is there to send."""

    period_s: float
    next_s: float = -math.inf

    def due(self, state_s: float) -> bool:
        """Whether to publish the state of ``state_s`` (and, if so, that it was)."""
        if state_s < self.next_s - STATE_TIME_TOLERANCE_S:
            return False
        self.next_s += self.period_s
        if self.next_s <= state_s + STATE_TIME_TOLERANCE_S:
            self.next_s = state_s + self.period_s
        return True


class _Port(asyncio.DatagramProtocol):
    """One bound UDP port of one vehicle's link."""

    def __init__(self, sim: Simulation, vehicle: int, link: int, loop: asyncio.AbstractEventLoop) -> None:
        self.sim, self.vehicle, self.link, self.loop = sim, vehicle, link, loop
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        self.sim.receive_datagram(self.vehicle, self.link, data, (str(addr[0]), int(addr[1])), self.loop.time())

    def error_received(self, exc: Exception) -> None:
        self.sim.counters["udp_errors"] += 1
        log.debug("vehicle %d link %d: %s", self.vehicle + 1, self.link, exc)


def _zenoh_config(settings: ZenohSettings) -> zenoh.Config:
    config = zenoh.Config()
    entries = zenoh_entries(
        settings.mode, settings.connect, settings.listen, settings.multicast_scouting, settings.access
    )
    for key, value in entries:
        config.insert_json5(key, value)
    return config


class _Lag:
    """How late the real-time loop wakes: a log line when it falls behind by more than the margin
    (once per episode) and when it catches up; the worst of an episode and the count of episodes."""

    def __init__(self, margin_s: float) -> None:
        self.margin_s = margin_s
        self.last_s = 0.0
        self.events = 0
        self._behind_since: float | None = None
        self._worst_s = 0.0

    def woke(self, late_s: float, now: float) -> None:
        self.last_s = max(0.0, late_s)
        if late_s > self.margin_s:
            if self._behind_since is None:
                self._behind_since, self._worst_s = now, late_s
                self.events += 1
                log.warning(
                    "fell behind real time by %.3f s (margin %.3f s): the host is too busy", late_s, self.margin_s
                )
            self._worst_s = max(self._worst_s, late_s)
        elif self._behind_since is not None and now - self._behind_since > 1.0:
            log.info("back on real time (worst lag %.3f s)", self._worst_s)
            self._behind_since = None


async def _join(settings: ZenohSettings, stop: asyncio.Event) -> zenoh.Session | None:
    """Open the Zenoh session, retrying with logged back-off until it opens; None if stopped first.
    zenoh.open runs on a daemon thread, so SIGTERM is handled while it blocks."""
    loop = asyncio.get_running_loop()
    delay = 0.5
    while not stop.is_set():
        opened: asyncio.Future[zenoh.Session | zenoh.ZError] = loop.create_future()

        def attempt(result: asyncio.Future[zenoh.Session | zenoh.ZError] = opened) -> None:
            try:
                outcome: zenoh.Session | zenoh.ZError = zenoh.open(_zenoh_config(settings))
            except zenoh.ZError as err:
                outcome = err
            loop.call_soon_threadsafe(_settle, result, outcome)

        threading.Thread(target=attempt, name="zenoh open", daemon=True).start()
        stopping: asyncio.Future[Any] = asyncio.ensure_future(stop.wait())
        waiting: set[asyncio.Future[Any]] = {opened, stopping}
        await asyncio.wait(waiting, return_when=asyncio.FIRST_COMPLETED)
        stopping.cancel()
        if not opened.done():
            return None
        outcome = opened.result()
        if isinstance(outcome, zenoh.Session):
            return outcome
        log.warning("cannot join Zenoh at %s: %s; retrying in %.1f s", list(settings.connect), outcome, delay)
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(stop.wait(), timeout=delay)
        delay = min(5.0, 2 * delay)
    return None


def _settle(future: asyncio.Future[Any], value: object) -> None:
    if not future.done():
        future.set_result(value)


def _link_report(sim: Simulation, vehicle: int) -> dict[str, Any]:
    v = sim.vehicles[vehicle]
    return {
        "vehicle": v.spec.name,
        "uplink": {"profile": _profile_dict(v.uplink.profile), "counters": dict(v.uplink.counters)},
        "downlink": {"profile": _profile_dict(v.downlink.profile), "counters": dict(v.downlink.counters)},
        "endpoint": dict(v.endpoint.counters),
        "setpoint_sources": [list(source) for source in v.endpoint.setpoint_sources(sim.time_s)],
        "setpoint_handovers": [
            {"t": t, "from": list(old), "to": list(new), "gap_s": gap}
            for t, old, new, gap in v.endpoint.setpoint_handovers
        ],
        "time_s": sim.time_s,
    }


def _with_lag(report: dict[str, Any], lag: _Lag) -> dict[str, Any]:
    """The link report with the real-time loop's lag (the process's status, on sim/<vehicle>/link)."""
    return {**report, "realtime": {"behind_s": lag.last_s, "behind_events": lag.events, "margin_s": lag.margin_s}}


def _describe(profile: LinkProfile) -> str:
    """The profile's non-default fields, for a log line."""
    default = LinkProfile()
    changed = [
        f"{f.name}={getattr(profile, f.name)}"
        for f in fields(LinkProfile)
        if getattr(profile, f.name) != getattr(default, f.name)
    ]
    return ", ".join(changed) or "ideal"


def _profile_dict(profile: LinkProfile) -> dict[str, Any]:
    return {f.name: getattr(profile, f.name) for f in fields(LinkProfile)}


def _apply_link_change(sim: Simulation, vehicle: int, body: dict[str, Any], now: float) -> None:
    """Change a live link: {"uplink": {...}, "downlink": {...}, "restart_clock": bool}; raises ValueError."""
    v = sim.vehicles[vehicle]
    restart = bool(body.get("restart_clock", False))
    for direction, emulator in (("uplink", v.uplink), ("downlink", v.downlink)):
        if direction in body:
            table = body[direction]
            if not isinstance(table, dict):
                raise ValueError(f"{direction} must be an object of profile fields")
            try:
                profile = LinkProfile.from_table(table)
            except (KeyError, TypeError) as err:
                raise ValueError(str(err)) from None
            emulator.set_profile(profile, now, restart_clock=restart)
    unknown = set(body) - {"uplink", "downlink", "restart_clock"}
    if unknown:
        raise ValueError(f"unknown field(s) {sorted(unknown)}")


async def run(config: SimProcessConfig, lockstep: tuple[list[str], float] | None = None) -> int:
    """Run until SIGTERM/SIGINT; returns the exit code. ``lockstep`` (participants, step in s), on
    a SimClockLoop: be the run's clock (mhg_common/lockstep.py) instead of pacing on real time."""
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(signum, stop.set)
    sim = Simulation(list(config.vehicles), config.settings, loop.time(), signing_clock_10us)
    ports: dict[tuple[int, int], _Port] = {}
    try:
        for i, spec in enumerate(config.vehicles):
            bindings = [(OFFBOARD_LINK, spec.offboard_local_port)]
            if spec.gcs_local_port is not None:
                bindings.append((GCS_LINK, spec.gcs_local_port))
            for link, port in bindings:
                _, protocol = await loop.create_datagram_endpoint(
                    functools.partial(_Port, sim, i, link, loop), local_addr=(config.bind_host, port)
                )
                ports[(i, link)] = protocol
    except OSError as err:
        log.error("cannot bind the MAVLink ports on %s: %s", config.bind_host, err)
        for protocol in ports.values():
            if protocol.transport is not None:
                protocol.transport.close()
        return 3
    metrics = SimMetrics()
    if config.metrics_port:
        serve(metrics, config.metrics_host, config.metrics_port)
        log.info("metrics on http://%s:%d/metrics", config.metrics_host, config.metrics_port)
    session = None
    if config.zenoh.enabled:
        session = await _join(config.zenoh, stop)
        if session is None:  # stopped while waiting for the router
            for protocol in ports.values():
                if protocol.transport is not None:
                    protocol.transport.close()
            return 0
    publishers = []
    queryables = []
    if session is not None:
        encoding = zenoh.Encoding(TRUTH_ENCODING)
        publishers = [session.declare_publisher(TRUTH_KEY, encoding=encoding)]

        def on_query(query: zenoh.Query, vehicle: int) -> None:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            done = loop.create_future()

            def handle() -> None:
                try:
                    if payload:
                        _apply_link_change(sim, vehicle, json.loads(payload), loop.time())
                    done.set_result(json.dumps(_with_lag(_link_report(sim, vehicle), lag)))
                except (ValueError, json.JSONDecodeError) as err:
                    done.set_result(json.dumps({"error": str(err)}))

            loop.call_soon_threadsafe(handle)
            reply = asyncio.run_coroutine_threadsafe(asyncio.wait_for(asyncio.shield(done), 2.0), loop).result()
            query.reply(query.key_expr, reply)

        for i, v in enumerate(config.vehicles):
            queryables.append(session.declare_queryable(f"sim/{v.name}/link", functools.partial(on_query, vehicle=i)))
    log.info(
        "vehicle_sim: %d x %s on %s (offboard ports %s), link up %s / down %s",
        len(config.vehicles), config.vehicles[0].model.name, config.bind_host,
        [v.offboard_local_port for v in config.vehicles], _describe(config.settings.uplink),
        _describe(config.settings.downlink),
    )  # fmt: skip
    clock = None
    truth_cadence = TruthCadence(1.0 / config.zenoh.truth_hz)
    seq = 0
    truth = TruthEncoder([v.name for v in config.vehicles])
    lag = _Lag(config.behind_margin_s)
    next_report = loop.time()
    wake = loop.time()
    # At least one wake-up per physics step (400 a second): each waits on one event, set by a timer
    # at the next deadline or by the stop, not on a fresh task per wait (asyncio.wait_for).
    woken = asyncio.Event()
    stopping = asyncio.ensure_future(stop.wait())
    stopping.add_done_callback(lambda _: woken.set())
    log.info("froze %d startup objects out of the garbage collector's full passes", freeze_startup())
    pauses = GcPauses().install()
    try:
        if lockstep is not None:
            if session is None or not isinstance(loop, SimClockLoop):
                log.error("lockstep needs Zenoh ([zenoh] enabled) and a SimClockLoop")
                return 2
            clock = Clock(loop, session, *lockstep)
            await clock.start(stop)  # False when stopped first: the loop below then does not run
        while not stop.is_set():
            if clock is not None:
                stepped = await clock.next_step(stop)
                if stepped is None:
                    break
            now = loop.time()
            if clock is None:  # in lockstep nothing can fall behind: the clock waits
                lag.woke(now - wake, now)
            if now >= next_report:
                metrics.publish(sim, lag.last_s, lag.events)
                next_report = now + 0.5
            sim.advance(now)
            for vehicle, link, data, addr in sim.datagrams_to_send(now):
                transport = ports[(vehicle, link)].transport
                if transport is not None:
                    transport.sendto(data, addr)
            if publishers and truth_cadence.due(sim.time_s):
                for publisher in publishers:
                    publisher.put(truth.encode(seq, sim))
                seq += 1
            if clock is not None:
                clock.stepped()  # after the truth and datagrams of this step, on the same session
                continue
            wake = min(sim.get_timer(), now + MAX_WAKE_S)  # the next physics step brings the next truth
            wake = max(wake, loop.time())
            woken.clear()
            timer = loop.call_at(wake, woken.set)
            await woken.wait()
            timer.cancel()
    finally:
        stopping.cancel()
        if clock is not None:
            clock.close()
        for queryable in queryables:
            queryable.undeclare()
        if session is not None:
            session.close()
        for protocol in ports.values():
            if protocol.transport is not None:
                protocol.transport.close()
        pauses.uninstall()
        log.info(
            "vehicle_sim stopped after %.1f s: %s; garbage collector: %s",
            sim.time_s - sim.vehicles[0].endpoint.boot_s, dict(sim.counters), pauses.to_json(),
        )  # fmt: skip
    return 0
