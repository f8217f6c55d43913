"""The gateway daemon for one vehicle: Zenoh poses in, MAVLink over UDP, status and commands on Zenoh.

Composition root. Zenoh's callback threads hand samples to the loop with ``call_soon_threadsafe``;
the core is stepped on the loop's monotonic clock. Datagrams go to the vehicle's address, learnt
from its first datagram (PX4 sends first). After each flush the pose-to-setpoint latency is
measured at the socket: send time minus the capture time of the pose the setpoint came from.
Publishes status at ``status_hz`` on ``gateway/<vehicle>/status``, answers JSON commands on
``gateway/<vehicle>/cmd`` ({"command": "start" | "hold" | "resume" | "land" | "estop"}), holds a
liveliness token ``gateway/<vehicle>/alive``. Commands with arguments: {"command": "goto",
"position_ned_m": [x, y, z], "speed_m_s": 0.5}, {"command": "trajectory", "name": "figure8",
"laps": 1, "speed": 1.0}; a refused one is answered {"error": ...}. SIGTERM lands, then exits (20 s at most).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import signal
import time
from pathlib import Path
from typing import Any, cast

import zenoh

from gateway.config import GatewayProcessConfig
from gateway.core import GatewayCore
from gateway.io.zenoh_config import zenoh_config
from gateway.supervisor import State

log = logging.getLogger("gateway")
MAVLINK_EPOCH_S = 1_420_070_400  # MAVLink 2 signing timestamps count 10 us from 2015-01-01 UTC
SIGTERM_LANDING_LIMIT_S = 20.0


class _VehiclePort(asyncio.DatagramProtocol):
    def __init__(self, core: GatewayCore, loop: asyncio.AbstractEventLoop, wake: asyncio.Event) -> None:
        self.core, self.loop, self.wake = core, loop, wake
        self.vehicle_addr: tuple[str, int] | None = None
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        if self.vehicle_addr is None:
            self.vehicle_addr = (str(addr[0]), int(addr[1]))
            log.info("vehicle found at %s:%d", *self.vehicle_addr)
        self.core.receive_datagram(data, self.loop.time())
        self.wake.set()


async def run(config: GatewayProcessConfig, log_dir: Path | None = None) -> int:
    """Run until stopped (or landed, with exit_when_landed); returns the exit code."""
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    wake = asyncio.Event()
    core = GatewayCore(config.settings, loop.time(), int((time.time() - MAVLINK_EPOCH_S) * 1e5))
    landing_since: list[float] = []

    def on_sigterm() -> None:
        if not landing_since:
            landing_since.append(loop.time())
            core.command("land")
            log.info("SIGTERM: landing, then exiting")
        wake.set()

    for signum in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(signum, on_sigterm)
    try:
        transport, port = await loop.create_datagram_endpoint(
            lambda: _VehiclePort(core, loop, wake), local_addr=(config.bind_host, config.local_port)
        )
    except OSError as err:
        log.error("cannot bind UDP %s:%d: %s", config.bind_host, config.local_port, err)
        return 3
    session = await _join(config, stop)
    if session is None:
        transport.close()
        return 0
    latencies: list[float] = []

    def on_pose(sample: zenoh.Sample) -> None:
        loop.call_soon_threadsafe(handle_pose, sample.payload.to_bytes(), str(sample.encoding))

    def handle_pose(payload: bytes, encoding: str) -> None:
        core.receive_pose(payload, encoding, loop.time())
        wake.set()

    def on_command(query: zenoh.Query) -> None:
        body = query.payload.to_bytes() if query.payload is not None else b""
        done: asyncio.Future[dict[str, str]] = loop.create_future()

        def apply() -> None:
            try:
                request = json.loads(body)
                name = str(request.pop("command"))
                core.command(name, request)
                done.set_result({"accepted": name})
            except (ValueError, KeyError, TypeError, AttributeError) as err:
                done.set_result({"error": f'expected {{"command": ..., args}}: {err}'})

        loop.call_soon_threadsafe(apply)
        reply = asyncio.run_coroutine_threadsafe(asyncio.wait_for(asyncio.shield(done), 2.0), loop).result()
        query.reply(query.key_expr, json.dumps(reply))

    prefix = f"gateway/{config.vehicle_name}"
    session.declare_subscriber(config.pose_key, on_pose)
    status = session.declare_publisher(f"{prefix}/status", encoding=zenoh.Encoding.APPLICATION_JSON)
    session.declare_queryable(f"{prefix}/cmd", on_command)
    token = session.liveliness().declare_token(f"{prefix}/alive")
    next_status = loop.time()
    started = False
    code = 0
    try:
        while not stop.is_set():
            now = loop.time()
            if now >= core.get_timer():
                core.handle_timer(now)
            out = core.datagrams_to_send()
            if out and port.vehicle_addr is not None and port.transport is not None:
                for data in out:
                    port.transport.sendto(data, port.vehicle_addr)
                if core.last_sent_capture_s is not None:
                    latencies.append(loop.time() - core.last_sent_capture_s)
                    core.last_sent_capture_s = None
            state = core.supervisor.state
            if config.autostart and not started and state is State.CONNECTED:
                core.command("start")
                started = True
            if now >= next_status:
                status.put(json.dumps(core.status()))
                next_status = now + 1.0 / config.status_hz
            finished = state in (State.LANDED, State.STOPPED) and (config.exit_when_landed or landing_since)
            if finished or (landing_since and now - landing_since[0] > SIGTERM_LANDING_LIMIT_S):
                if state is State.STOPPED and not landing_since:
                    code = 1
                break
            wake.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(wake.wait(), timeout=max(0.0, min(core.get_timer(), next_status) - loop.time()))
    finally:
        status.put(json.dumps(core.status()))
        token.undeclare()
        session.close()
        transport.close()
        if log_dir is not None:
            _write_log(log_dir, core, latencies)
        log.info("gateway stopped in state %s (%s)", core.supervisor.state.value, core.supervisor.reason)
    return code


async def _join(config: GatewayProcessConfig, stop: asyncio.Event) -> zenoh.Session | None:
    delay = 0.5
    while not stop.is_set():
        try:
            return zenoh.open(zenoh_config(config.zenoh.mode, config.zenoh.connect, config.zenoh.multicast_scouting))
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
        "counters": {
            "gateway": dict(core.counters),
            "mocap": dict(core.ingest.counters),
            "link": dict(core.session.counters),
        },
    }
    (log_dir / "gateway.json").write_text(json.dumps(summary))
