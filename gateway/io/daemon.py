"""The gateway daemon for one or many vehicles: Zenoh poses in, MAVLink over UDP, status and
commands on Zenoh.

Composition root. One Zenoh session serves every vehicle; each vehicle has its own core, its own
UDP socket on its own port (PX4 SITL's 14540 + instance) and its own keys below. Zenoh's
callback threads hand samples to the loop with ``call_soon_threadsafe``; the cores are stepped
on the loop's monotonic clock. Datagrams go to the vehicle's address, learnt from its first
datagram (PX4 sends first). A tick a pose ran is sent at once, and the pose-to-setpoint latency
is measured at the socket: send time minus the capture time of the pose the setpoint came from.
Publishes status at ``status_hz`` on ``gateway/<vehicle>/status``, answers JSON commands on
``gateway/<vehicle>/cmd`` ({"command": "start" | "hold" | "resume" | "land" | "estop"}), holds a
liveliness token ``gateway/<vehicle>/alive``. Commands with arguments: {"command": "goto",
"position_ned_m": [x, y, z], "speed_m_s": 0.5}, {"command": "trajectory", "name": "figure8",
"laps": 1, "speed": 1.0}; a refused one is answered {"error": ...}. SIGTERM lands every vehicle,
then exits (20 s at most). With several vehicles the process exits when all have landed, and
each writes its log to its own sub-directory ``<log_dir>/<vehicle>/``.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import json
import logging
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import zenoh

from gateway.commands import parse_command
from gateway.config import GatewayProcessConfig, VehicleConfig
from gateway.core import GatewayCore
from gateway.io.zenoh_config import zenoh_config
from gateway.supervisor import State
from mhg_common.mavlink_signing import timestamp_10us

log = logging.getLogger("gateway")
SIGTERM_LANDING_LIMIT_S = 20.0
COMMAND_REPLY_TIMEOUT_S = 2.0


class VehiclePort(asyncio.DatagramProtocol):
    """One vehicle's UDP socket: datagrams to its core, the vehicle's address learnt from what the core took."""

    def __init__(self, core: GatewayCore, loop: asyncio.AbstractEventLoop, wake: asyncio.Event) -> None:
        self.core, self.loop, self.wake = core, loop, wake
        self.vehicle_addr: tuple[str, int] | None = None
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        sender = (str(addr[0]), int(addr[1]))
        # Only a datagram the core took from the vehicle (signed, with signing on) moves the
        # address: a stray or forged datagram diverts nothing.
        if self.core.receive_datagram(data, self.loop.time()) and sender != self.vehicle_addr:
            log.info("vehicle %s at %s:%d", "moved to" if self.vehicle_addr else "found", *sender)
            self.vehicle_addr = sender
        self.wake.set()


@dataclass(eq=False)
class _Flown:
    """One vehicle in this process: its core, socket, Zenoh declarations and latency samples."""

    config: VehicleConfig
    core: GatewayCore
    port: VehiclePort
    transport: asyncio.DatagramTransport
    latencies: list[float] = field(default_factory=list)
    replies: dict[int, asyncio.Future[dict[str, str]]] = field(default_factory=dict)
    started: bool = False
    status: Any = None
    token: Any = None

    def flush(self, now: float) -> None:
        """Answer commands the core has decided; send what it queued (a setpoint's latency is
        measured as it leaves the socket)."""
        while (reply := self.core.next_reply()) is not None:
            future = self.replies.pop(reply[0], None)
            if future is not None and not future.done():
                future.set_result(reply[1])
        out = self.core.datagrams_to_send(now)
        if out and self.port.vehicle_addr is not None:
            for data in out:
                self.transport.sendto(data, self.port.vehicle_addr)
            if self.core.last_sent_capture_s is not None:
                self.latencies.append(now - self.core.last_sent_capture_s)
                self.core.last_sent_capture_s = None


def wall_clock_10us() -> int:
    """The wall clock as a MAVLink signing timestamp (the one clock the signing layer reads)."""
    return timestamp_10us(time.time())


async def run(config: GatewayProcessConfig, log_dir: Path | None = None) -> int:
    """Run until stopped (or every vehicle landed, with exit_when_landed); returns the exit code."""
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    wake = asyncio.Event()
    landing_since: list[float] = []
    flown: list[_Flown] = []

    def on_sigterm() -> None:
        if not landing_since:
            landing_since.append(loop.time())
            for v in flown:
                v.core.command("land", None, loop.time())
            log.info("SIGTERM: landing %d vehicle(s), then exiting", len(flown))
        wake.set()

    for signum in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(signum, on_sigterm)
    for vehicle in config.vehicles:
        core = GatewayCore(vehicle.settings, loop.time(), wall_clock_10us)
        try:
            transport, port = await loop.create_datagram_endpoint(
                functools.partial(VehiclePort, core, loop, wake),
                local_addr=(config.bind_host, vehicle.local_port),
            )
        except OSError as err:
            log.error("%s: cannot bind UDP %s:%d: %s", vehicle.name, config.bind_host, vehicle.local_port, err)
            for v in flown:
                v.transport.close()
            return 3
        flown.append(_Flown(vehicle, core, port, transport))
    session = await _join(config, stop)
    if session is None:
        for v in flown:
            v.transport.close()
        return 0

    def on_pose(v: _Flown) -> Callable[[zenoh.Sample], None]:
        def receive(sample: zenoh.Sample) -> None:
            loop.call_soon_threadsafe(handle_pose, v, sample.payload.to_bytes(), str(sample.encoding))

        return receive

    def handle_pose(v: _Flown, payload: bytes, encoding: str) -> None:
        now = loop.time()
        v.core.receive_pose(payload, encoding, now)
        v.flush(loop.time())  # a tick this pose ran goes out at once, not after the next wake-up

    def on_command(v: _Flown) -> Callable[[zenoh.Query], None]:
        def answer(query: zenoh.Query) -> None:
            body = query.payload.to_bytes() if query.payload is not None else b""
            done: asyncio.Future[dict[str, str]] = loop.create_future()

            def apply() -> None:
                try:
                    name, args = parse_command(body)
                    v.replies[v.core.command(name, args, loop.time())] = done
                    v.flush(loop.time())  # an estop is taken at once: its kill leaves now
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

    for v in flown:
        prefix = f"gateway/{v.config.name}"
        session.declare_subscriber(v.config.pose_key, on_pose(v))
        v.status = session.declare_publisher(f"{prefix}/status", encoding=zenoh.Encoding.APPLICATION_JSON)
        session.declare_queryable(f"{prefix}/cmd", on_command(v))
        v.token = session.liveliness().declare_token(f"{prefix}/alive")
    log.info("flying %s", ", ".join(f"{v.config.name} on UDP {v.config.local_port}" for v in flown))
    next_status = loop.time()
    code = 0
    try:
        while not stop.is_set():
            now = loop.time()
            for v in flown:
                if now >= v.core.get_timer():
                    v.core.handle_timer(now)
                v.flush(loop.time())
                if config.autostart and not v.started and v.core.supervisor.state is State.CONNECTED:
                    v.core.command("start", None, now)
                    v.started = True
            if now >= next_status:
                for v in flown:
                    v.status.put(json.dumps(v.core.status()))
                next_status = now + 1.0 / config.status_hz
            states = [v.core.supervisor.state for v in flown]
            down = all(state in (State.LANDED, State.STOPPED) for state in states)
            finished = down and (config.exit_when_landed or landing_since)
            if finished or (landing_since and now - landing_since[0] > SIGTERM_LANDING_LIMIT_S):
                if State.STOPPED in states and not landing_since:
                    code = 1
                break
            wake.clear()
            deadline = min(*(v.core.get_timer() for v in flown), next_status)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(wake.wait(), timeout=max(0.0, deadline - loop.time()))
    finally:
        for v in flown:
            v.status.put(json.dumps(v.core.status()))
            v.token.undeclare()
        session.close()
        for v in flown:
            v.transport.close()
            if log_dir is not None:
                _write_log(log_dir if len(flown) == 1 else log_dir / v.config.name, v.core, v.latencies)
            log.info(
                "%s stopped in state %s (%s)", v.config.name, v.core.supervisor.state.value, v.core.supervisor.reason
            )
    return code


async def _join(config: GatewayProcessConfig, stop: asyncio.Event) -> zenoh.Session | None:
    delay = 0.5
    while not stop.is_set():
        try:
            return zenoh.open(zenoh_config(config.zenoh))
        except zenoh.ZError as err:
            log.warning("cannot join Zenoh at %s: %s; retrying in %.1f s", list(config.zenoh.connect), err, delay)
        await asyncio.sleep(delay)
        delay = min(5.0, 2 * delay)
    return None


def _write_log(log_dir: Path, core: GatewayCore, latencies: list[float]) -> None:
    log_dir.mkdir(parents=True, exist_ok=True)
    with (log_dir / "flight.jsonl").open("w") as f:
        for record in core.log:
            f.write(json.dumps(record.to_json()) + "\n")
    summary = {
        "transitions": [[t, a.value, b.value, why] for t, a, b, why in core.supervisor.transitions],
        "latency_s": latencies,
        "session_boot_s": core.session.boot_s,  # ticks' time_boot_ms count from here (monotonic clock)
        "counters": {
            "gateway": dict(core.counters),
            "mocap": dict(core.ingest.counters),
            "link": dict(core.session.counters),
        },
    }
    (log_dir / "gateway.json").write_text(json.dumps(summary))
