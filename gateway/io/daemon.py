"""The gateway daemon for one or many vehicles: Zenoh poses in, MAVLink over UDP, status and
commands on Zenoh, a streamed flight log and a Prometheus endpoint.

Composition root. One Zenoh session serves every vehicle; each vehicle has its own core and its
own keys below, and its UDP port (by default PX4 SITL's 14540 + min(instance, 9)); vehicles on one
port share its socket, demultiplexed by system id (``SharedPort``). Zenoh's
callback threads hand samples to the loop through latest-wins slots (gateway/io/pose_slot.py): one
per body key (``mocap/<body>/pose``) and one for whole frames (``[mocap] frame_key``, default
``mocap/frame``), which are decoded once, and whose rows are gated and filtered for every vehicle
in one pass (gateway/frame_fanout.py, gateway/fleet_poses.py); the cores are stepped on the loop's
monotonic clock, each vehicle on its own loop timer (its core's next deadline), so
the work per wake-up is that of the vehicles with something due, not a scan of all of them.
Datagrams go to the vehicle's address, learnt (and re-learnt) only from datagrams the core took
from the vehicle. A tick a pose ran is sent at once, and the
pose-to-setpoint latency is measured at the socket into a fixed-size histogram.

Zenoh: status at ``[service] status_hz`` on ``gateway/<vehicle>/status``; JSON commands on
``gateway/<vehicle>/cmd`` (gateway/commands.py), each answered with the verdict of the tick that
takes it. Ownership (gateway/ownership.py, docs/scale-out.md): several gateways may share a
vehicle; the one that owns it holds the token ``gateway/<vehicle>/alive/<gateway id>/<claim>``,
answers ``gateway/<vehicle>/cmd`` and publishes its status; a standby streams nothing to the
vehicle, publishes its status on ``gateway/<vehicle>/standby/<gateway id>`` and takes over when
the owner's token goes. Every gateway answers ``gateway/<vehicle>/cmd/<gateway id>`` (claim and
release there, the rest only while it owns the vehicle), and a standby holds
``gateway/<vehicle>/alive/<gateway id>/standby``. An owner that hears no Zenoh router stops
streaming at once if it knew a standby (checked every ``ROUND_PERIOD_S``); alone, it flies on.

Lifecycle (docs/operations.md):
  * SIGTERM or SIGINT: a vehicle in the air (supervisor.IN_AIR) is landed, 20 s at most; one on
    the ground is stood down and disarmed if armed; the process exits when every vehicle is down
    (within a second if none flew) — also while Zenoh is still unreachable. A second SIGTERM or
    SIGINT exits at once: the vehicles are left to PX4's offboard-loss failsafe (COM_OF_LOSS_T).
  * SIGHUP re-reads the config: the log level, ``status_hz`` and a tighter geofence (with its
    margins) are applied; any other change is refused with a log line; it never stops anything.
  * With ``--log-dir``, each vehicle's tick records stream to ``flight.jsonl`` (rotated, gzipped;
    gateway/io/flight_log.py) and ``gateway.json`` (transitions, latency histogram, counters) is
    rewritten every 5 s and at exit, so a killed gateway leaves its log up to its last second.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import json
import logging
import math
import os
import signal
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, cast

import numpy as np
import orjson
import zenoh

from gateway.autostart import Autostart
from gateway.commands import OWNERSHIP_COMMANDS, SafetySettings, parse_command
from gateway.config import ConfigError, GatewayProcessConfig, VehicleConfig, describe, load_gateway_config
from gateway.core import GatewayCore
from gateway.fleet import GatewayFleet
from gateway.frame_fanout import FrameFanout
from gateway.frame_wire import WireFrame, bodies_key
from gateway.io.flight_log import FlightLog
from gateway.io.logs import for_vehicle
from gateway.io.metrics import GatewayMetrics, serve, snapshot
from gateway.io.pose_slot import PoseSlot
from gateway.io.systemd import notify, watchdog_period_s
from gateway.io.udp import RECEIVE_BUFFER_BYTES, bind_udp, drain
from gateway.io.udp import receive_buffer_bytes as udp_buffer_bytes
from gateway.io.zenoh_config import zenoh_config
from gateway.latency import LatencyHistogram
from gateway.ownership import Lost, Ownership, Role, Took, parse_token_key
from gateway.staggered import Staggered
from gateway.supervisor import IN_AIR, State
from mhg_common import lockstep
from mhg_common.gc_pauses import GcPauses, freeze_startup
from mhg_common.mavlink_frames import FrameHeader, split_frames
from mhg_common.mavlink_signing import timestamp_10us
from mhg_common.ros_clock import RosClock
from mhg_geometry.rotations import IntArray

log = logging.getLogger("gateway")
HANDLED_SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)
SIGTERM_LANDING_LIMIT_S = 20.0
GROUND_DISARM_WAIT_S = 1.0
"""How long a shutdown waits for a grounded vehicle to report itself disarmed."""
SUMMARY_PERIOD_S = 5.0
COMMAND_REPLY_TIMEOUT_S = 2.0
ZENOH_DEFAULT_LEASE_S = 10.0
"""Zenoh's transport lease when ``[zenoh] lease_s`` is not set."""
ROUND_PERIOD_S = 0.05
"""How often the loop goes over every vehicle (autostart, shutdown progress, exit_when_landed)."""
STATUSES_PER_S_MAX = 200.0
"""The most statuses a process publishes a second, its whole fleet together (``status_period_s``)."""


def status_period_s(status_hz: float, vehicles: int) -> float:
    """Each vehicle's status period: ``1 / status_hz``, lengthened so the fleet's statuses stay
    within ``STATUSES_PER_S_MAX`` a second (10 Hz up to 20 vehicles, 2 Hz at 100).

    A status costs about 70 µs of the loop (its JSON and the Zenoh put); 100 vehicles at 10 Hz
    were 7% of a core, 12% of a 64-vehicle gateway's py-spy samples, CPU taken from the ticks."""
    return max(1.0 / status_hz, vehicles / STATUSES_PER_S_MAX)


def wall_clock_10us() -> int:
    """The wall clock as a MAVLink signing timestamp (the one clock the signing layer reads)."""
    return timestamp_10us(time.time())


class VehiclePort(asyncio.DatagramProtocol):
    """One vehicle's UDP socket: datagrams to its core, the vehicle's address learnt from what the core took."""

    def __init__(self, core: GatewayCore, loop: asyncio.AbstractEventLoop) -> None:
        self.core, self.loop = core, loop
        self.vehicle_addr: tuple[str, int] | None = None
        self.transport: asyncio.DatagramTransport | None = None
        self.on_input: Callable[[], None] | None = None
        """Called after a datagram that left the core something to send (the daemon sends it and
        re-arms the core's timer); one that left nothing moved no deadline earlier (``has_output``),
        and at a fleet's ~31 telemetry datagrams a second per vehicle the call is not free."""

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        sender = (str(addr[0]), int(addr[1]))
        # Only a datagram the core took from the vehicle (signed, with signing on) moves the
        # address: a stray or forged datagram diverts nothing.
        if self.core.receive_datagram(data, self.loop.time()) and sender != self.vehicle_addr:
            log.info("vehicle %s at %s:%d", "moved to" if self.vehicle_addr else "found", *sender)
            self.vehicle_addr = sender
        if self.on_input is not None and self.core.has_output():
            self.on_input()


class SharedPort(asyncio.DatagramProtocol):
    """One UDP socket for every vehicle configured on its port, demultiplexed by system id.

    PX4 SITL sends instances 9 and up to one port, and a radio or a MAVLink router serves a whole
    fleet through one: each frame goes to the vehicle whose system id it carries (its frames of one
    datagram together), so each core sees only its vehicle and learns that vehicle's address.
    Frames of systems not flown here, and datagrams that are not whole frames, go to the port's
    first vehicle, whose link counters count them (``other_systems``, ``bad_datagrams``). One
    vehicle on the port: each datagram is handed over whole, unsplit."""

    def __init__(self, ports: list[tuple[int, VehiclePort]], drain_from: socket.socket | None = None) -> None:
        self._first = ports[0][1]
        self._by_sysid = dict(ports)
        self._all = [port for _, port in ports]
        self._drain_from = drain_from
        """The bound socket, read for what else waits after each datagram (gateway/io/udp.py);
        None in lockstep, whose loop counts every datagram its transports hand over."""
        self._sockname: Any = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._sockname = transport.get_extra_info("sockname")
        for port in self._all:
            port.connection_made(transport)

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        self._route(data, addr)
        if self._drain_from is not None:
            try:
                for more, sender in drain(self._drain_from):
                    self._route(more, sender)
            except OSError as err:
                self.error_received(err)

    def error_received(self, exc: Exception) -> None:
        """A receive error on the socket (an ICMP error for an earlier send): counted on the
        port's first vehicle, logged once per socket, the socket read on."""
        counters = self._first.core.counters
        if not counters["udp_receive_errors"]:
            log.warning("UDP receive error on %s (counted as udp_receive_errors): %s", self._sockname, exc)
        counters["udp_receive_errors"] += 1

    def _route(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        frames = split_frames(data) if len(self._all) > 1 else None
        if frames is None:
            self._first.datagram_received(data, addr)
            return
        routed: dict[VehiclePort, list[FrameHeader]] = {}
        for frame in frames:
            routed.setdefault(self._by_sysid.get(frame.sysid, self._first), []).append(frame)
        for port, mine in routed.items():
            whole = len(mine) == len(frames)
            port.datagram_received(data if whole else b"".join(data[f.start : f.end] for f in mine), addr)


@dataclass
class _Liveness:
    """When the loop last went round, and how long a stall may last before this gateway must
    assume the routers dropped its tokens: its Zenoh lease less one keep-alive interval (Zenoh
    sends one every quarter lease, so the routers last heard it at most that long before the stall)."""

    round_s: float
    limit_s: float
    routers_heard: bool = True
    """Whether the last round found a Zenoh router connected (what the ownership rule steps on)."""

    on_stall: Callable[[float, float], None] | None = None
    """What the daemon does about a stall (``check``): each owner yields, at (now, gap_s)."""

    def stalled_s(self, now: float) -> float:
        """How long since the last round, when that is past the limit; else 0."""
        gap = now - self.round_s
        return gap if gap > self.limit_s else 0.0

    def check(self, now: float) -> None:
        """Hand a stall past the limit to ``on_stall`` before anything acts on the time that passed.

        The rounds call this, and so does every vehicle's timer and each mocap frame: when a
        frozen process resumes, asyncio runs whichever is due first, and a vehicle's timer run
        before the round would find the vehicle unheard for the whole freeze and stop it as
        fallen silent, while the owner should have yielded to the standby flying it by then."""
        if (gap := self.stalled_s(now)) and self.on_stall is not None:
            self.round_s = now
            self.on_stall(now, gap)


@dataclass(eq=False)
class _Flown:
    """One vehicle in this process: its core, socket, Zenoh declarations, log and latency."""

    config: VehicleConfig
    core: GatewayCore
    port: VehiclePort
    transport: asyncio.DatagramTransport
    clock: Callable[[], float]
    """The loop's clock (the sim clock in lockstep), read when a setpoint has left the socket."""
    flight_log: FlightLog | None = None
    latency: LatencyHistogram = field(default_factory=LatencyHistogram)
    latency_sum_s: float = 0.0
    replies: dict[int, asyncio.Future[dict[str, str]]] = field(default_factory=dict)
    autostart: Autostart = field(default_factory=Autostart)
    status: Any = None
    standby_status: Any = None
    ownership: Ownership | None = None
    token: Any = None
    """The liveliness token this gateway holds for the vehicle (while it claims or owns it)."""
    token_key: str | None = None
    standby_token: Any = None
    """The token that shows this gateway standing by for the vehicle (gateway/ownership.py)."""
    standby_token_key: str | None = None
    owner_queryable: Any = None
    """``gateway/<vehicle>/cmd``, declared while this gateway owns the vehicle."""
    ownership_timer: asyncio.TimerHandle | None = None
    liveness: _Liveness | None = None
    """Shared by every vehicle of the process; while the loop is stalled past it, nothing is sent
    (the next round decides whether this gateway still owns its vehicles)."""
    timer: asyncio.TimerHandle | None = None
    timer_due_s: float = math.inf
    sent_s: float | None = None
    """When the first datagram since the last flush left (the loop's clock), for the tick's row."""
    stopped: bool = False
    """Set by ``stop_timer`` when the daemon stops: no timer is armed again. Mocap frames Zenoh
    queued on the loop before its session closed are still delivered as ``asyncio.run`` winds
    down, and each would re-arm the timer and send on the closed socket (a traceback per vehicle
    in the log of every large fleet's shutdown)."""

    def send(self, now: float) -> None:
        """Put what the core queued on the wire (nothing while the loop is stalled: ``liveness``).
        A fleet's frame calls this as each tick's setpoint is queued (``GatewayFleet.receive_frame``),
        before the ticks' bookkeeping; ``flush`` calls it for the rest."""
        if self.transport.is_closing():  # the daemon stopped (``stopped``): the core's queue stays unsent
            return
        stalled = self.liveness is not None and self.liveness.stalled_s(now) > 0.0
        out = [] if stalled else self.core.datagrams_to_send(now)
        if out and self.port.vehicle_addr is not None:
            for data in out:
                self.transport.sendto(data, self.port.vehicle_addr)
            if self.sent_s is None:
                self.sent_s = self.clock()

    def flush(self, now: float) -> None:
        """Answer decided commands, send what the core queued, stream tick records. A setpoint's
        latency is measured as it leaves the socket; a tick's row says when that was (``sent``:
        the first send since the last flush, which is the tick's own when its setpoint went out
        early)."""
        while (reply := self.core.next_reply()) is not None:
            if (why := self.autostart.replied(reply[0], reply[1], now)) is not None:
                log.warning(
                    "autostart: %s; trying again in %.0f s",
                    why,
                    self.autostart.delay_s,
                    extra={"vehicle": self.config.name},
                )
            future = self.replies.pop(reply[0], None)
            if future is not None and not future.done():
                future.set_result(reply[1])
            elif reply[1].get("accepted", reply[1].get("refused")) == "take_over":
                log.info("ownership: take-over %s", reply[1], extra={"vehicle": self.config.name})
        records = []
        while (record := self.core.next_record()) is not None:
            records.append(record)
        self.send(now)
        sent_s, self.sent_s = self.sent_s, None
        if sent_s is not None and self.core.last_sent_capture_s is not None:
            self.latency.add(sent_s - self.core.last_sent_capture_s)
            self.latency_sum_s += sent_s - self.core.last_sent_capture_s
            self.core.last_sent_capture_s = None
        if self.flight_log is not None:
            for record in records:
                row = record.to_json()
                row["sent"] = sent_s if record.rates_frd_rad_s is not None else None
                self.flight_log.write(row, now)

    def step(self, loop: asyncio.AbstractEventLoop) -> None:
        """After any input to the core: send what it queued, and wake for its next deadline.

        Each vehicle has its own loop timer, so a fleet's wake-ups cost per vehicle that is due,
        never a scan of all of them. A timer already set earlier than the core's deadline stays:
        it fires, finds nothing due, and sets the next one."""
        self.flush(loop.time())
        if self.stopped:
            return
        due = self.core.get_timer()
        if self.timer is not None and self.timer_due_s <= due:
            return
        if self.timer is not None:
            self.timer.cancel()
        self.timer_due_s = due
        self.timer = loop.call_at(due, self._on_timer, loop)

    def _on_timer(self, loop: asyncio.AbstractEventLoop) -> None:
        self.timer, self.timer_due_s = None, math.inf
        now = loop.time()
        if self.liveness is not None:
            self.liveness.check(now)
        if now >= self.core.get_timer():
            self.core.handle_timer(now)
        self.step(loop)

    def stop_timer(self) -> None:
        """No more wake-ups (the daemon is stopping), not even after a late input (``stopped``)."""
        self.stopped = True
        if self.timer is not None:
            self.timer.cancel()
            self.timer = None

    def summary(self) -> dict[str, Any]:
        """gateway.json: transitions, the latency histogram, every counter."""
        core = self.core
        return {
            "transitions": [[t, a.value, b.value, why] for t, a, b, why in core.supervisor.transitions],
            "latency": self.latency.to_json(),
            "session_boot_s": core.session.boot_s,  # ticks' time_boot_ms count from here (monotonic clock)
            "counters": {
                "gateway": dict(core.counters),
                "mocap": dict(core.ingest.counters),
                "link": dict(core.session.counters),
            },
        }


@dataclass
class _Lifecycle:
    """What the signal handlers change: the shutdown's start, the status rate, the running config."""

    config: GatewayProcessConfig
    status_hz: float
    signalled: asyncio.Event
    at_once: asyncio.Event
    shutdown_s: float | None = None


async def run(
    config: GatewayProcessConfig,
    log_dir: Path | None = None,
    config_path: Path | None = None,
    pinned_log_level: str | None = None,
) -> int:
    """Run until stopped (or every vehicle landed, with exit_when_landed); returns the exit code."""
    loop = asyncio.get_running_loop()
    wake = asyncio.Event()
    life = _Lifecycle(config, config.service.status_hz, asyncio.Event(), asyncio.Event())
    flown: list[_Flown] = []

    def on_stop(signum: int) -> None:
        name = signal.Signals(signum).name
        if life.shutdown_s is not None:
            log.warning("second %s: exiting now; PX4's offboard-loss failsafe takes any vehicle in the air", name)
            life.at_once.set()
        else:
            life.shutdown_s = loop.time()
            life.signalled.set()
            airborne = [v.config.name for v in flown if v.core.shut_down(loop.time())]
            log.info("%s: landing %s, then exiting", name, ", ".join(airborne) if airborne else "nothing (none flies)")
        wake.set()

    def on_hup() -> None:
        if config_path is not None:
            life.config = _reload(life, flown, config_path, pinned_log_level)
        wake.set()

    # Python-level handlers, not loop.add_signal_handler: asyncio's dispatch rides on the loop's
    # self-pipe, and a signal that arrives while that pipe is full is lost (gateway/io/pose_slot.py).
    # A Python handler runs on the main thread at the next bytecode, full pipe or not.
    def python_handler(signum: int, _frame: object) -> None:
        if signum == signal.SIGHUP:
            loop.call_soon_threadsafe(on_hup)
        else:
            loop.call_soon_threadsafe(on_stop, signum)

    previous = {signum: signal.signal(signum, python_handler) for signum in HANDLED_SIGNALS}
    try:
        return await _serve(config, log_dir, life, loop, wake, flown)
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


async def _serve(
    config: GatewayProcessConfig,
    log_dir: Path | None,
    life: _Lifecycle,
    loop: asyncio.AbstractEventLoop,
    wake: asyncio.Event,
    flown: list[_Flown],
) -> int:
    """Bind one socket per configured port (shared by the vehicles on it), join Zenoh, fly; the
    sockets and logs closed whatever happens."""
    fleet = GatewayFleet([v.settings for v in config.vehicles], loop.time(), wall_clock_10us)
    ports = [VehiclePort(core, loop) for core in fleet.cores]
    by_port: dict[int, list[tuple[VehicleConfig, VehiclePort]]] = {}
    for vehicle, port in zip(config.vehicles, ports, strict=True):
        by_port.setdefault(vehicle.local_port, []).append((vehicle, port))
    transports: dict[int, asyncio.DatagramTransport] = {}
    granted: set[int] = set()
    in_lockstep = isinstance(loop, lockstep.SimClockLoop)
    for number, on_port in by_port.items():
        try:
            sock = bind_udp(config.bind_host, number)
            granted.add(udp_buffer_bytes(sock))
            demux = [(v.settings.target_sysid, port) for v, port in on_port]
            transports[number], _ = await loop.create_datagram_endpoint(
                functools.partial(SharedPort, demux, None if in_lockstep else sock), sock=sock
            )
        except OSError as err:
            names = ", ".join(v.name for v, _ in on_port)
            log.error("%s: cannot bind UDP %s:%d: %s", names, config.bind_host, number, err)
            for transport in transports.values():
                transport.close()
            return 3
    log.info(
        "UDP receive buffer per port: %d of the %d bytes asked (net.core.rmem_max caps it: docs/operations.md)",
        min(granted),
        RECEIVE_BUFFER_BYTES,
    )
    rotate = int(config.service.log_rotate_mb * 1024 * 1024)
    for vehicle, port in zip(config.vehicles, ports, strict=True):
        where = None if log_dir is None else (log_dir if len(config.vehicles) == 1 else log_dir / vehicle.name)
        flight_log = FlightLog(where, rotate) if where else None
        flown.append(_Flown(vehicle, port.core, port, transports[vehicle.local_port], loop.time, flight_log))
        port.on_input = functools.partial(flown[-1].step, loop)
    metrics = GatewayMetrics()
    if config.service.metrics_port:
        serve(metrics, config.service.metrics_host, config.service.metrics_port)
        log.info("metrics on http://%s:%d/metrics", config.service.metrics_host, config.service.metrics_port)
    session = await _join(config, life.signalled)
    try:
        if session is None:
            return 0
        return await _fly(config, session, flown, fleet, life, loop, wake, metrics, log_dir)
    finally:
        for v in flown:
            v.transport.close()
            if v.flight_log is not None:
                v.flight_log.close()
                _write_summary(v)
                v.flight_log = None  # a pose callback still queued on the loop must not write to it
            for_vehicle(log, v.config.name).info(
                "stopped in state %s (%s)", v.core.supervisor.state.value, v.core.supervisor.reason
            )


async def _fly(
    config: GatewayProcessConfig,
    session: zenoh.Session,
    flown: list[_Flown],
    fleet: GatewayFleet,
    life: _Lifecycle,
    loop: asyncio.AbstractEventLoop,
    wake: asyncio.Event,
    metrics: GatewayMetrics,
    log_dir: Path | None,
) -> int:
    """The joined daemon: declarations, then the loop until every vehicle is down."""

    def on_pose(v: _Flown) -> Callable[[zenoh.Sample], None]:
        slot = PoseSlot(loop, functools.partial(handle_pose, v))

        def receive(sample: zenoh.Sample) -> None:
            slot.put(sample.payload.to_bytes(), str(sample.encoding))

        return receive

    def handle_pose(v: _Flown, payload: bytes, encoding: str, superseded: int) -> None:
        if superseded:
            v.core.ingest.counters["superseded"] += superseded
        now = loop.time()
        liveness.check(now)
        v.core.receive_pose(payload, encoding, now)
        v.step(loop)  # a tick this pose ran goes out at once, not after the next wake-up

    def handle_frame(frame: WireFrame, vehicles: IntArray, body_rows: IntArray, superseded: int) -> None:
        if superseded:
            for i in vehicles.tolist():
                flown[i].core.ingest.counters["superseded"] += superseded
        now = loop.time()
        liveness.check(now)
        for i in fleet.receive_frame(frame, vehicles, body_rows, now, lambda i: flown[i].send(now)):
            flown[i].step(loop)  # the tick's records, the rest queued, its timer; a pose alone changes no deadline

    def on_frame(slot: PoseSlot) -> Callable[[zenoh.Sample], None]:
        def receive(sample: zenoh.Sample) -> None:
            slot.put(sample.payload.to_bytes(), str(sample.encoding))

        return receive

    def on_command(v: _Flown) -> Callable[[zenoh.Query], None]:
        def answer(query: zenoh.Query) -> None:
            body = query.payload.to_bytes() if query.payload is not None else b""
            done: asyncio.Future[dict[str, str]] = loop.create_future()

            def apply() -> None:
                ownership = cast(Ownership, v.ownership)
                try:
                    name, args = parse_command(body)
                    if name in OWNERSHIP_COMMANDS:
                        now = loop.time()
                        why = ownership.claim(now, wall_ms()) if name == "claim" else ownership.release(now)
                        done.set_result(
                            {"accepted": name, "detail": ownership.standing.value}
                            if why is None
                            else {"refused": name, "reason": why}
                        )
                        settle_ownership(v)
                    elif not ownership.flies:
                        v.core.counters["command_not_owner"] += 1
                        owner = ownership.owner_id or "no gateway"
                        done.set_result(
                            {
                                "refused": name,
                                "reason": f"{ownership.gateway_id} is {ownership.standing.value} for "
                                f"{v.config.name}; {owner} owns it",
                            }
                        )
                    else:
                        v.replies[v.core.command(name, args, loop.time())] = done
                        v.step(loop)  # an estop is taken at once: its kill leaves now
                except ValueError as err:
                    v.core.counters["command_malformed"] += 1
                    done.set_result({"refused": "?", "reason": str(err)})
                wake.set()

            loop.call_soon_threadsafe(apply)
            try:
                reply = asyncio.run_coroutine_threadsafe(
                    asyncio.wait_for(asyncio.shield(done), COMMAND_REPLY_TIMEOUT_S), loop
                ).result()
            except TimeoutError:
                reply = {"refused": "?", "reason": f"no verdict within {COMMAND_REPLY_TIMEOUT_S:g} s"}
            query.reply(query.key_expr, json.dumps(reply))

        return answer

    def on_token(v: _Flown) -> Callable[[zenoh.Sample], None]:
        def receive(sample: zenoh.Sample) -> None:
            loop.call_soon_threadsafe(token_changed, v, str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        return receive

    def token_changed(v: _Flown, key: str, present: bool) -> None:
        ownership = cast(Ownership, v.ownership)
        claim = parse_token_key(v.config.name, key)
        if claim is None:
            v.core.counters["ownership_stray_tokens"] += 1
            for_vehicle(log, v.config.name).warning("ownership: %s is no claim (not obeyed)", key)
            return
        standbys = set(ownership.standbys)
        (ownership.token_put if present else ownership.token_gone)(claim, loop.time())
        if ownership.standbys != standbys:
            for_vehicle(log, v.config.name).info("ownership: standing by now: %s", sorted(ownership.standbys) or "none")
        settle_ownership(v)

    def settle_ownership(v: _Flown) -> None:
        """Advance v's ownership rule and do what it says: the token, the owner's queryable, the
        core; wake again at the rule's next deadline. Cheap when nothing changed (every round)."""
        ownership = cast(Ownership, v.ownership)
        now = loop.time()
        flying_on = ownership.cut_off_flying
        ownership.step(now, wall_ms(), liveness.routers_heard)
        if ownership.cut_off_flying != flying_on:
            vlog = for_vehicle(log, v.config.name)
            if flying_on:
                vlog.info("ownership: Zenoh routers heard again")
            else:
                vlog.warning("ownership: cut off from every Zenoh router; no standby known, so flying on")
        key = None if ownership.mine is None else ownership.mine.key(v.config.name)
        changed = key != v.token_key
        if changed:
            if v.token is not None:
                v.token.undeclare()
            v.token = None if key is None else session.liveliness().declare_token(key)
            v.token_key = key
        standby = ownership.standby_token
        standby_key = None if standby is None else standby.key(v.config.name)
        if standby_key != v.standby_token_key:
            if v.standby_token is not None:
                v.standby_token.undeclare()
            v.standby_token = None if standby_key is None else session.liveliness().declare_token(standby_key)
            v.standby_token_key = standby_key
        for event in ownership.take_events():
            changed = True
            vlog = for_vehicle(log, v.config.name)
            if isinstance(event, Took):
                vlog.info("ownership: %s (%s)", event.why, key)
                v.owner_queryable = session.declare_queryable(f"gateway/{v.config.name}/cmd", on_command(v))
                v.core.set_owner(True, now, event.why, take_over=event.from_owner)
            elif isinstance(event, Lost):
                vlog.warning("ownership lost: %s; streaming stopped", event.why)
                if v.owner_queryable is not None:
                    v.owner_queryable.undeclare()
                    v.owner_queryable = None
                v.core.set_owner(False, now, event.why)
        due = ownership.next_deadline(now)
        if v.ownership_timer is not None and (changed or v.ownership_timer.when() != due):
            v.ownership_timer.cancel()
            v.ownership_timer = None
        if math.isfinite(due) and v.ownership_timer is None:
            v.ownership_timer = loop.call_at(due, settle_ownership, v)
        if changed:
            v.step(loop)  # a takeover's first setpoint, or nothing more after a loss, at once

    # Before any declaration: the collection it runs takes ~0.1 s, in which no token could be heard.
    log.info("froze %d startup objects out of the garbage collector's full passes", freeze_startup())
    gateway_id = config.ownership.gateway_id
    if any(v.config.role is Role.STANDBY for v in flown):
        if len(config.zenoh.connect) < 2:
            log.warning("a standby with one Zenoh router: its death separates this gateway (docs/scale-out.md)")
        if config.zenoh.lease_s is None:
            log.warning(
                "a standby on Zenoh's %.0f s lease: a cut-off owner's vehicle is taken over that late "
                "(set [zenoh] lease_s, docs/scale-out.md)",
                ZENOH_DEFAULT_LEASE_S,
            )
    lease_s = config.zenoh.lease_s if config.zenoh.lease_s is not None else ZENOH_DEFAULT_LEASE_S
    liveness = _Liveness(loop.time(), 0.75 * lease_s)

    def yield_after_stall(now: float, stall_s: float) -> None:
        log.warning("the loop stalled %.2f s (past 3/4 of the Zenoh lease): yielding what it owns", stall_s)
        for v in flown:
            cast(Ownership, v.ownership).stalled(now, stall_s)
            settle_ownership(v)

    liveness.on_stall = yield_after_stall
    for v in flown:
        v.liveness = liveness
        prefix = f"gateway/{v.config.name}"
        v.ownership = Ownership(v.config.name, gateway_id, v.config.role, config.ownership.settings, loop.time())
        v.core.set_owner(False, loop.time(), "not claimed yet")
        session.declare_subscriber(v.config.pose_key, on_pose(v))
        v.status = session.declare_publisher(f"{prefix}/status", encoding=zenoh.Encoding.APPLICATION_JSON)
        v.standby_status = session.declare_publisher(
            f"{prefix}/standby/{gateway_id}", encoding=zenoh.Encoding.APPLICATION_JSON
        )
        session.declare_queryable(f"{prefix}/cmd/{gateway_id}", on_command(v))
        session.liveliness().declare_subscriber(f"{prefix}/alive/**", on_token(v), history=True)
        settle_ownership(v)
    if config.frame_key:
        fanout = FrameFanout(
            [v.config.body for v in flown],
            [v.core.ingest.counters for v in flown],
            handle_frame,
            flown[0].core.ingest.settings.default_frame_id,
        )
        session.declare_subscriber(config.frame_key, on_frame(PoseSlot(loop, fanout.receive, bodies_key)))
    member = lockstep.join(session)  # on vehicle_sim's sim clock from here, if the loop is one
    log.info("flying %s", ", ".join(f"{v.config.name} on UDP {v.config.local_port}" for v in flown))
    for v in flown:
        cast(Ownership, v.ownership).listen_from(loop.time())  # the tokens queued meanwhile are heard from here
    notify(f"READY=1\nSTATUS=joined Zenoh; {len(flown)} vehicle(s)")
    watchdog = watchdog_period_s()
    next_watchdog = next_round = loop.time()
    # Statuses and summaries a slice of the fleet at a time: a fleet's burst would be a frame's wait.
    status_period = status_period_s(life.status_hz, len(flown))
    if status_period > 1.0 / life.status_hz:
        log.info(
            "statuses at %.3g Hz per vehicle, not status_hz %g: %d vehicles, %g statuses a second at most",
            1.0 / status_period, life.status_hz, len(flown), STATUSES_PER_S_MAX,
        )  # fmt: skip
    statuses = Staggered(len(flown), status_period, loop.time())
    summaries = Staggered(len(flown) if log_dir is not None else 0, SUMMARY_PERIOD_S, loop.time())
    ros_clock = RosClock()  # on the monotonic clock loop.time() reads
    fleet.poses.set_ros_clock(ros_clock.offset_ns())
    pauses = GcPauses().install()
    snapshots = [snapshot(v.config.name, v.core, v.latency, v.latency_sum_s) for v in flown]
    metrics.publish(snapshots, True, pauses.to_json())
    for v in flown:
        v.step(loop)  # each vehicle's timer armed (its heartbeat is due now); from here each run re-arms it
    code = 0
    try:
        while not life.at_once.is_set():
            now = loop.time()
            if now >= next_round or wake.is_set():
                # The rounds over every vehicle: ownership (an owner that hears no router stops
                # now), a signal's landing, autostart, what nothing else sent. Each vehicle's own
                # traffic is handled by its own timer (_Flown.step).
                liveness.routers_heard = _routers_heard(session, config.zenoh.mode)
                liveness.check(now)
                liveness.round_s = now
                for v in flown:
                    settle_ownership(v)
                    if config.autostart and life.shutdown_s is None and cast(Ownership, v.ownership).flies:
                        state = v.core.supervisor.state
                        if (why := v.autostart.observe(state, now)) is not None:
                            log.warning(
                                "autostart: %s; trying again in %.0f s",
                                why,
                                v.autostart.delay_s,
                                extra={"vehicle": v.config.name},
                            )
                        if v.autostart.due(state, now):
                            v.autostart.issued(v.core.command("start", None, now))
                    if v.core.has_output():  # what nothing else sent; else no deadline moved earlier
                        v.step(loop)
                next_round = now + ROUND_PERIOD_S
            if now >= statuses.next_s:
                statuses.set_period(status_period_s(life.status_hz, len(flown)))  # SIGHUP may have changed it
                for i in statuses.due(now):
                    v = flown[i]
                    if i == 0:  # once a status period
                        fleet.poses.set_ros_clock(ros_clock.offset_ns())  # measured again: NTP slews
                        metrics.update_gc(pauses.to_json())
                    _publish_status(v)
                    if config.service.metrics_port:
                        metrics.update(i, snapshot(v.config.name, v.core, v.latency, v.latency_sum_s))
            if watchdog is not None and now >= next_watchdog:
                notify("WATCHDOG=1")  # from the loop itself: a stuck loop misses it and systemd restarts us
                next_watchdog = now + watchdog
            if now >= summaries.next_s:
                for i in summaries.due(now):
                    _write_summary(flown[i])
            if life.shutdown_s is not None:
                if member is not None:
                    member.stopping()  # in lockstep: should the clock be gone, the landing limit still runs out
                if all(_stood_down(v, now - life.shutdown_s) for v in flown):
                    break
                if now - life.shutdown_s > SIGTERM_LANDING_LIMIT_S:
                    log.warning("landing took longer than %.0f s: exiting anyway", SIGTERM_LANDING_LIMIT_S)
                    break
            else:
                states = [v.core.supervisor.state for v in flown]
                if config.exit_when_landed and all(s in (State.LANDED, State.STOPPED) for s in states):
                    code = 1 if State.STOPPED in states else 0
                    break
            wake.clear()
            deadline = min(next_round, statuses.next_s, summaries.next_s)
            if watchdog is not None:
                deadline = min(deadline, next_watchdog)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(wake.wait(), timeout=max(0.0, deadline - loop.time()))
    finally:
        notify("STOPPING=1")
        for v in flown:
            v.stop_timer()
            if v.ownership_timer is not None:
                v.ownership_timer.cancel()
            v.flush(loop.time())
            _publish_status(v)
            for token in (v.token, v.standby_token):
                if token is not None:
                    token.undeclare()
        if member is not None:
            member.close()
        session.close()
        pauses.uninstall()
        log.info("garbage collector while flying: %s", pauses.to_json())
    return code


def wall_ms() -> int:
    """The wall clock in milliseconds: what an ownership claim is numbered from."""
    return time.time_ns() // 1_000_000


def _routers_heard(session: zenoh.Session, mode: str) -> bool:
    """Whether the session holds a connection to any Zenoh router now (a peer: or to any peer);
    Zenoh drops one after the router's lease unheard, and a client then tries its next endpoint."""
    if list(session.info.routers_zid()):
        return True
    return mode == "peer" and bool(list(session.info.peers_zid()))


def _publish_status(v: _Flown) -> None:
    """The owner's status on gateway/<vehicle>/status; a standby's on its standby key."""
    ownership = cast(Ownership, v.ownership)
    (v.status if ownership.flies else v.standby_status).put(_status_payload(v.core, ownership))


def _stood_down(v: _Flown, since_signal_s: float) -> bool:
    """Down for the shutdown: not in the air, and disarmed (or given a second to report it)."""
    if v.core.supervisor.state in IN_AIR:
        return False
    return not v.core.session.armed or since_signal_s >= GROUND_DISARM_WAIT_S


async def _join(config: GatewayProcessConfig, signalled: asyncio.Event) -> zenoh.Session | None:
    """Open the Zenoh session, retrying with back-off; None if a signal comes first.

    zenoh.open runs on a daemon thread, so a signal is handled while it blocks (an unreachable
    router), and the process can exit without waiting for it."""
    loop = asyncio.get_running_loop()
    delay = 0.5
    while not signalled.is_set():
        opened: asyncio.Future[zenoh.Session | zenoh.ZError] = loop.create_future()

        def attempt(result: asyncio.Future[zenoh.Session | zenoh.ZError] = opened) -> None:
            try:
                outcome: zenoh.Session | zenoh.ZError = zenoh.open(zenoh_config(config.zenoh))
            except zenoh.ZError as err:
                outcome = err
            loop.call_soon_threadsafe(_settle, result, outcome)

        threading.Thread(target=attempt, name="zenoh open", daemon=True).start()
        stop: asyncio.Future[object] = asyncio.ensure_future(signalled.wait())
        waiting: set[asyncio.Future[Any]] = {opened, stop}
        await asyncio.wait(waiting, return_when=asyncio.FIRST_COMPLETED)
        stop.cancel()
        if not opened.done():
            return None
        outcome = opened.result()
        if isinstance(outcome, zenoh.Session):
            return outcome
        log.warning("cannot join Zenoh at %s: %s; retrying in %.1f s", list(config.zenoh.connect), outcome, delay)
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(signalled.wait(), timeout=delay)
        delay = min(5.0, 2 * delay)
    return None


def _settle(future: asyncio.Future[Any], value: object) -> None:
    if not future.done():
        future.set_result(value)


def _reload(life: _Lifecycle, flown: list[_Flown], path: Path, pinned_log_level: str | None) -> GatewayProcessConfig:
    """SIGHUP: apply the log level, status_hz and a tighter fence; refuse the rest; returns the config now in force."""
    old = life.config
    try:
        new = load_gateway_config(path)
    except ConfigError as err:
        log.error("SIGHUP: %s; keeping the running settings", err)
        return old
    applied: list[str] = []
    if new.service.log_level != old.service.log_level and pinned_log_level is None:
        logging.getLogger().setLevel(new.service.log_level)
        applied.append(f"log_level {new.service.log_level}")
    if new.service.status_hz != old.service.status_hz:
        life.status_hz = new.service.status_hz
        applied.append(f"status_hz {new.service.status_hz:g}")
    fences = {v.name: v.settings.safety for v in new.vehicles}
    kept = {v.name: v.settings.safety for v in old.vehicles}
    for v in flown:
        fence, was = fences.get(v.config.name), kept[v.config.name]
        if fence is None or _same_fence(fence, was):
            continue
        if _tighter(fence, was):
            v.core.set_safety(fence)
            kept[v.config.name] = fence
            applied.append(
                f"{v.config.name}'s fence {fence.geofence_min_ned_m.tolist()}..{fence.geofence_max_ned_m.tolist()}"
            )
        else:
            log.warning("SIGHUP: %s's new fence is not inside the running one: not applied", v.config.name)
    if _comparable(describe(new)) != _comparable(describe(old)):
        log.warning("SIGHUP: %s changed more than log level, status_hz and fences: restart to apply the rest", path)
    log.info("SIGHUP: applied %s", ", ".join(applied) if applied else "nothing")
    vehicles = tuple(replace(c, settings=replace(c.settings, safety=kept[c.name])) for c in old.vehicles)
    level = new.service.log_level if pinned_log_level is None else old.service.log_level
    return replace(old, vehicles=vehicles, service=replace(old.service, log_level=level, status_hz=life.status_hz))


def _same_fence(a: SafetySettings, b: SafetySettings) -> bool:
    return bool(
        np.array_equal(a.geofence_min_ned_m, b.geofence_min_ned_m)
        and np.array_equal(a.geofence_max_ned_m, b.geofence_max_ned_m)
        and (a.min_height_m, a.stopping_margin_m, a.max_deceleration_m_s2)
        == (b.min_height_m, b.stopping_margin_m, b.max_deceleration_m_s2)
    )


def _tighter(new: SafetySettings, old: SafetySettings) -> bool:
    """Inside the old fence on every side, with margins no smaller."""
    return bool(
        np.all(new.geofence_min_ned_m >= old.geofence_min_ned_m)
        and np.all(new.geofence_max_ned_m <= old.geofence_max_ned_m)
        and new.min_height_m >= old.min_height_m
        and new.stopping_margin_m >= old.stopping_margin_m
        and new.max_deceleration_m_s2 <= old.max_deceleration_m_s2
    )


def _comparable(described: dict[str, Any]) -> dict[str, Any]:
    """describe() without what SIGHUP may change."""
    out: dict[str, Any] = json.loads(json.dumps(described))
    out["service"].pop("log_level")
    out["service"].pop("status_hz")
    for v in out["vehicles"]:
        v.pop("geofence_ned_m")
    return out


def _status_payload(core: GatewayCore, ownership: Ownership) -> bytes:
    """The status JSON, by orjson: a fleet publishes ten a second per vehicle, and orjson encodes
    it in a fraction of the json module's time. Counter keys that are enums (the estimator's outcomes) are written
    as their values, as json writes them."""
    status = core.status()
    status["ownership"] = ownership.status()
    return orjson.dumps(status, option=orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS)


def _write_summary(v: _Flown) -> None:
    """gateway.json beside the flight log, replaced atomically (a reader never sees half of it)."""
    if v.flight_log is None:
        return
    target = v.flight_log.directory / "gateway.json"
    partial = target.with_suffix(".json.partial")
    partial.write_text(json.dumps(v.summary()))
    os.replace(partial, target)
