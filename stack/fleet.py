"""A fleet stack as real processes on loopback: router, vehicle_sim with N vehicles, the simulated
mocap with N bodies, and ONE gateway process flying them all. For the latency and scale
benchmarks and the fleet system test.

Every port is free-chosen (nothing fixed, so it runs beside another stack); every process is
stopped by its PID on exit. With ``relay=True`` a small UDP relay sits between each vehicle and the
gateway and stamps every SET_ATTITUDE_TARGET as it arrives: the pose-to-setpoint latency measured
at the receiving socket. The setpoint carries the tick's time (time_boot_ms); the gateway's flight
log carries, per tick, its time and the capture time of the pose it used, so each received setpoint
is matched to its pose.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import random
import selectors
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from gateway.config import SITL_MAX_PORT_OFFSET
from gateway.io.flight_log import read_flight_log
from gateway.io.udp import bind_udp
from gateway.latency import LatencyHistogram
from mocap.wire import TRUTH_KEY
from stack.launch import TruthRecorder, free_tcp_port, started, truth_subscriber, zenoh_client

SET_ATTITUDE_TARGET = 82


def ephemeral_port_floor(default: int = 32768) -> int:
    """The lowest port the kernel hands out to sockets bound to port 0 (Linux's
    ip_local_port_range; ``default``, Linux's own default, elsewhere)."""
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return default


def free_udp_range(count: int, low: int = 10000, high: int | None = None) -> int:
    """The first of ``count`` consecutive UDP ports free on 127.0.0.1 right now.

    Chosen below the kernel's ephemeral range (``high`` defaults to its floor): a port there is
    free when checked but may be handed to any socket bound to port 0 (a relay's, Zenoh's) before
    the process meant to bind it does, and then that vehicle never connects."""
    high = ephemeral_port_floor() if high is None else high
    if high - low <= count:
        raise RuntimeError(f"no room for {count} consecutive UDP ports in {low}..{high}")
    start = random.randrange(low, high - count)
    for base in [*range(start, high - count, count), *range(low, start, count)]:
        sockets: list[socket.socket] = []
        try:
            for port in range(base, base + count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sockets.append(s)
                s.bind(("127.0.0.1", port))
            return int(base)
        except OSError:
            continue
        finally:
            for s in sockets:
                s.close()
    raise RuntimeError(f"no {count} consecutive free UDP ports in {low}..{high}")


def _message_id(frame: bytes) -> int | None:
    """The message id of a MAVLink 2 frame (magic 0xFD), or None."""
    if len(frame) >= 10 and frame[0] == 0xFD:
        return frame[7] | frame[8] << 8 | frame[9] << 16
    return None


def _sender(datagram: bytes) -> int | None:
    """The system id in a datagram's first MAVLink header (2: magic 0xFD; 1: 0xFE), or None. The
    relay only needs to know whose telemetry it forwards: read from the header, not parsed (every
    vehicle's 31 frames a second pass through this process, on the cores of the stack measured)."""
    if len(datagram) >= 6 and datagram[0] == 0xFD:
        return datagram[5]
    if len(datagram) >= 4 and datagram[0] == 0xFE:
        return datagram[3]
    return None


@dataclass(eq=False)
class Relay:
    """Forwards one vehicle's UDP both ways; stamps each setpoint from the gateway on arrival.

    Its own socket towards the gateway, so the gateway sees each vehicle at its own address even
    where vehicles share a port (PX4 SITL's instances 9 and up): setpoints come back on the socket
    of the vehicle they are for."""

    sysid: int
    vehicle_side: socket.socket
    gateway_side: socket.socket
    gateway_addr: tuple[str, int]
    arrivals: list[tuple[int, float]] = field(default_factory=list)  # (time_boot_ms, monotonic s)
    vehicle_addr: tuple[str, int] | None = None

    def from_vehicle(self, data: bytes, addr: tuple[str, int]) -> None:
        self.vehicle_addr = addr
        self.gateway_side.sendto(data, self.gateway_addr)

    def on_gateway(self) -> None:
        data = self.gateway_side.recv(65536)
        now = time.monotonic()
        if _message_id(data) == SET_ATTITUDE_TARGET and len(data) >= 14:
            self.arrivals.append((int.from_bytes(data[10:14], "little"), now))
        if self.vehicle_addr is not None:
            self.vehicle_side.sendto(data, self.vehicle_addr)


@contextlib.contextmanager
def relays(links: list[tuple[int, int, int]]) -> Iterator[list[Relay]]:
    """Relays, one per (system id, port the vehicle sends to, gateway port), in that order; one
    socket per distinct vehicle-side port, each datagram handed to the relay of its sender's system
    id (one the relays do not know is dropped: the gateway would drop it too)."""
    selector = selectors.DefaultSelector()
    made: list[Relay] = []
    listening: dict[int, tuple[socket.socket, dict[int, Relay]]] = {}
    stop = threading.Event()

    def on_vehicle(vehicle_side: socket.socket, by_sysid: dict[int, Relay]) -> None:
        data, addr = vehicle_side.recvfrom(65536)
        sysid = _sender(data)
        relay = by_sysid.get(sysid) if sysid is not None else None
        if relay is not None:
            relay.from_vehicle(data, addr)

    for sysid, vehicle_port, gateway_port in links:
        if vehicle_port not in listening:
            # The gateway's buffer (gateway/io/udp.py): 91 vehicles on one port overflowed the
            # default during take-off (8679 datagrams dropped here in a 100-vehicle hover).
            vehicle_side = bind_udp("127.0.0.1", vehicle_port)
            listening[vehicle_port] = (vehicle_side, {})
            handler = functools.partial(on_vehicle, *listening[vehicle_port])
            selector.register(vehicle_side, selectors.EVENT_READ, handler)
        vehicle_side, by_sysid = listening[vehicle_port]
        gateway_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        gateway_side.bind(("127.0.0.1", 0))
        relay = Relay(sysid, vehicle_side, gateway_side, ("127.0.0.1", gateway_port))
        by_sysid[sysid] = relay
        selector.register(gateway_side, selectors.EVENT_READ, relay.on_gateway)
        made.append(relay)

    def pump() -> None:
        while not stop.is_set():
            for key, _ in selector.select(timeout=0.1):
                try:
                    key.data()
                except OSError as err:  # a peer not up yet (ICMP unreachable): counted as lost, go on
                    if err.errno is None:
                        raise

    thread = threading.Thread(target=pump, name="relay", daemon=True)
    thread.start()
    try:
        yield made
    finally:
        stop.set()
        thread.join(timeout=2.0)
        selector.close()
        for relay in made:
            relay.gateway_side.close()
        for vehicle_side, _ in listening.values():
            vehicle_side.close()


@dataclass(eq=False)
class FleetStack:
    """A running fleet stack: a Zenoh session to command it, truth and the newest status per
    vehicle, relays if asked."""

    names: list[str]
    session: zenoh.Session
    truth: dict[str, TruthRecorder]
    """Each vehicle's ground truth (empty when the stack records none: ``fleet_stack``)."""
    relays: list[Relay]
    run_dir: Path
    pids: dict[str, int]
    """Each process of the stack by name: router, gateway, vehicle_sim, mocap."""
    latest: dict[str, bytes] = field(default_factory=dict)
    """Each vehicle's newest status as published, decoded only when asked (``status``)."""
    lock: threading.Lock = field(default_factory=threading.Lock)

    def on_status(self, sample: zenoh.Sample) -> None:
        """The subscriber callback for ``gateway/*/status`` (Zenoh calls it from its thread): one
        subscriber for the fleet, the payload kept as it came. This process shares the host's two
        cores with the stack it measures: 32 vehicles publish 320 statuses a second, and a
        subscriber per vehicle (a Python thread each) that parsed every one took a share of a core
        (``hovering``)."""
        name = str(sample.key_expr).split("/")[1]
        payload = sample.payload.to_bytes()
        with self.lock:
            self.latest[name] = payload

    def command(self, name: str, request: dict[str, Any]) -> dict[str, Any]:
        """Send one JSON command to gateway/<name>/cmd; the reply (``{}`` if none came)."""
        for reply in self.session.get(f"gateway/{name}/cmd", payload=json.dumps(request), timeout=5.0):
            if reply.ok is not None:
                answer: dict[str, Any] = json.loads(reply.ok.payload.to_bytes())
                return answer
        return {}

    def start(self, name: str, within_s: float = 2.0) -> dict[str, Any]:
        """Send ``start`` to ``name``, again every 0.1 s while it is refused, for up to ``within_s``;
        the last reply. The simulated mocap hides each body for 0.1 s at 0.05/s, so in a large
        fleet some body is likely to be hidden at the moment its start arrives, and the gateway
        rightly refuses to start a vehicle without a fresh estimate."""
        deadline = time.monotonic() + within_s
        while "refused" in (reply := self.command(name, {"command": "start"})) and time.monotonic() < deadline:
            time.sleep(0.1)
        return reply

    def status(self, name: str) -> dict[str, Any]:
        """The newest status the gateway published for ``name`` (``{}`` before the first)."""
        with self.lock:
            payload = self.latest.get(name)
        return {} if payload is None else dict(json.loads(payload))

    def wait_for_state(self, names: list[str], states: set[str], timeout_s: float) -> bool:
        """Wait until every named vehicle's newest status is in one of ``states``."""
        return self._wait(lambda: all(self.status(n).get("state") in states for n in names), timeout_s)

    def wait_for_phase(self, names: list[str], phases: set[str], timeout_s: float) -> bool:
        """Wait until every named vehicle's newest status is in one of the mission ``phases``."""
        return self._wait(lambda: all(self.status(n).get("tick", {}).get("phase") in phases for n in names), timeout_s)

    @staticmethod
    def _wait(done: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if done():
                return True
            time.sleep(0.05)  # status arrives at 10 Hz: polling twice as often loses nothing
        return False


def _sim_config(count: int, offboard_port: int, remote_port: int, endpoint: str, spacing_m: float, columns: int) -> str:
    return f"""[sim]
vehicles = {count}
preset = "hummingbird"
seed = 3
spacing_m = {spacing_m}
columns = {columns}

[link]
profile = "ideal"

[mavlink]
offboard_port = {offboard_port}
offboard_remote_port = {remote_port}
gcs_link = false

[zenoh]
mode = "client"
connect = ["{endpoint}"]
"""


def _mocap_config(names: list[str], endpoint: str, rate_hz: float, occlusions: bool) -> str:
    bodies = "".join(f'[[bodies]]\nname = "{n}"\nvehicle = "{n}"\n\n' for n in names)
    occlusion = "" if occlusions else "occlusion_rate_per_s = 0.0\n"
    return f"""[zenoh]
mode = "client"
connect = ["{endpoint}"]

[publish]
encoding = "frame"

[source]
kind = "sim"

{bodies}[sim]
seed = 1
rate_hz = {rate_hz}
frame = "z_up"
{occlusion}"""


def _gateway_config(
    names: list[str], ports: list[int], endpoint: str, spacing_m: float, columns: int, slot_fences: bool, mission: str
) -> str:
    entries = []
    for i, (n, p) in enumerate(zip(names, ports, strict=True)):
        entry = f'[[vehicles]]\nname = "{n}"\npreset = "hummingbird"\nlocal_port = {p}\n'
        if slot_fences:  # the cell of its slot (vehicle_sim's layout): half the spacing each way, 3 m up
            north, east = spacing_m * (i // columns), spacing_m * (i % columns)
            half = 0.5 * spacing_m
            entry += f"geofence_min_ned_m = [{north - half}, {east - half}, -3.0]\n"
            entry += f"geofence_max_ned_m = [{north + half}, {east + half}, 0.0]\n"
        entries.append(entry + "\n")
    vehicles = "".join(entries)
    reach = spacing_m * max(columns, -(-len(names) // columns)) + 5.0
    return f"""{vehicles}{mission}[control]
tuning = "default"
rate_hz = 16.0

[mocap]
shared_clock = true

[mavlink]
link_latency_s = 0.0

[safety]
geofence_min_ned_m = [-5.0, -5.0, -3.0]
geofence_max_ned_m = [{reach}, {reach}, 0.0]

[zenoh]
mode = "client"
connect = ["{endpoint}"]
"""


@contextlib.contextmanager
def fleet_stack(
    run_dir: Path,
    count: int,
    relay: bool = False,
    mocap_rate_hz: float = 200.0,
    spacing_m: float = 1.0,
    columns: int | None = None,
    slot_fences: bool = False,
    mission: str = "",
    record_truth: bool = True,
    occlusions: bool = True,
) -> Iterator[FleetStack]:
    """Start the fleet stack; on exit, SIGTERM the gateway (it lands everything) and stop all by PID.
    The gateway's logs land in run_dir/gateway-log (per vehicle when count > 1). Vehicles stand
    ``spacing_m`` apart in rows of ``columns`` (default: one row); with ``slot_fences`` each has
    its own fence, the cell around its slot; ``mission`` is a gateway.toml [mission] table.
    ``record_truth``: record every vehicle's ``sim/truth`` (``FleetStack.truth``); off where nothing
    reads it, since this process runs on the same cores as the stack it measures. ``occlusions``:
    the simulated mocap's burst occlusions (its other artifacts stay)."""
    columns = count if columns is None else columns
    run_dir.mkdir(parents=True, exist_ok=True)
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    names = [f"vehicle{i + 1}" for i in range(count)]
    # One block: the vehicles' ports, the gateway's, and the relays' (when relaying).
    vehicle_base = free_udp_range(count * (3 if relay else 2))
    gateway_base = vehicle_base + count
    relay_base = gateway_base + count if relay else gateway_base
    # PX4 SITL's port rule on both sides (vehicle_sim sends instance i to base + min(i, 9)): the
    # gateway's default ports, its vehicles 10 and up on one socket told apart by system id.
    gateway_ports = [gateway_base + min(i, SITL_MAX_PORT_OFFSET) for i in range(count)]
    (run_dir / "sim.toml").write_text(_sim_config(count, vehicle_base, relay_base, endpoint, spacing_m, columns))
    (run_dir / "mocap.toml").write_text(_mocap_config(names, endpoint, mocap_rate_hz, occlusions))
    (run_dir / "gateway.toml").write_text(
        _gateway_config(names, gateway_ports, endpoint, spacing_m, columns, slot_fences, mission)
    )
    with contextlib.ExitStack() as stack:
        router = stack.enter_context(started(["-m", "stack.router", "--listen", endpoint], run_dir / "router.log"))
        session = stack.enter_context(zenoh_client(endpoint, wait_s=10.0))
        truth = {n: TruthRecorder(n) for n in names} if record_truth else {}
        if truth:
            session.declare_subscriber(TRUTH_KEY, truth_subscriber(truth.values()))
        links = [(i + 1, relay_base + p - gateway_base, p) for i, p in enumerate(gateway_ports)]
        made = stack.enter_context(relays(links)) if relay else []
        gateway = stack.enter_context(
            started(
                ["-m", "gateway", "--config", str(run_dir / "gateway.toml"), "--log-dir", str(run_dir / "gateway-log")],
                run_dir / "gateway.log",
                stop_timeout_s=25.0,
            )
        )
        sim = stack.enter_context(
            started(["-m", "vehicle_sim", "--config", str(run_dir / "sim.toml")], run_dir / "sim.log")
        )
        mocap = stack.enter_context(
            started(["-m", "mocap", "--config", str(run_dir / "mocap.toml")], run_dir / "mocap.log")
        )
        pids = {"router": router.pid, "gateway": gateway.pid, "vehicle_sim": sim.pid, "mocap": mocap.pid}
        fleet = FleetStack(names, session, truth, made, run_dir, pids)
        session.declare_subscriber("gateway/*/status", fleet.on_status)
        try:
            yield fleet
        finally:
            if gateway.poll() is None:  # the gateway first: it lands the fleet while vehicles still fly
                gateway.send_signal(signal.SIGTERM)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    gateway.wait(timeout=25.0)


def gateway_logs(run_dir: Path, names: list[str]) -> dict[str, tuple[list[dict[str, Any]], dict[str, Any]]]:
    """Per vehicle: the flight log rows and gateway.json of a finished fleet run."""
    base = run_dir / "gateway-log"
    out = {}
    for n in names:
        directory = base if len(names) == 1 else base / n
        rows = read_flight_log(directory)
        out[n] = (rows, json.loads((directory / "gateway.json").read_text()))
    return out


@dataclass(frozen=True, slots=True)
class FleetMeasurement:
    """What one timed hover of a fleet showed: latencies at the receiving sockets (s), the rate of
    each vehicle's ticks' setpoints leaving the gateway (Hz, from the first to the last in the
    window; the half-period repeats are not counted), the gateway process's CPU time over the window (s), the
    latency as the gateway measured it at its own socket, and the part spent inside the gateway
    (from the pose's arrival to its setpoint leaving the gateway's socket, both stamped by the
    gateway on the host's monotonic clock: the flight log's ``pose_arrival`` and ``sent``).

    Latencies are those of setpoints a pose triggered. A tick the timer ran because no pose came
    in time (the simulated mocap occludes a body now and then, 0.05/s for 0.1 s on average) flies
    the newest pose it has, which is older with every such tick: its "latency" measures the
    occlusion, not the gateway. Those setpoints are counted in ``from_stale_pose`` instead."""

    count: int
    window_s: float
    latencies_s: list[float]
    rates_hz: dict[str, float]
    gateway_cpu_s: float
    at_gateway_socket: LatencyHistogram
    in_gateway_s: list[float]
    from_stale_pose: int
    to_gateway_s: list[float]
    """From the capture time to the pose's arrival at the gateway, for the same setpoints as
    ``in_gateway_s``: the simulated mocap's own latency and Zenoh's hop through the router."""


POSE_TRIGGERED_S = 0.010
"""A tick a pose triggered starts within about a millisecond of that pose's arrival; one the timer
ran starts half a control period or more after the newest pose (no pose came in that window), so
10 ms tells them apart at any rate up to 50 Hz."""


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process, all its threads, from /proc (Linux), in seconds."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@contextlib.contextmanager
def hovering(run_dir: Path, count: int, mocap_rate_hz: float = 200.0) -> Iterator[FleetStack]:
    """The fleet stack with relays, ``count`` vehicles taken off and hovering for 2 s; RuntimeError
    if they do not all connect or take off. No truth is recorded: a hover's figures come from the
    gateway's logs and the relays, and this process runs on the cores it measures (at 32
    vehicles the truth and a status subscriber per vehicle took 0.09 of its 0.19 cores).

    The mocap has no occlusions here: its bursts (0.05 a second per body, 0.1 s mean) hide a body
    for longer than the supervisor's 0.5 s with odds e^-5, about once in a 30 s flight of 100
    vehicles, and that vehicle then lands by design (2 of 100 did in one hover); a capacity
    figure must not fail on the mocap model. Its latency, jitter, noise, dropouts and outliers stay."""
    with fleet_stack(
        run_dir, count, relay=True, mocap_rate_hz=mocap_rate_hz, spacing_m=1.0, record_truth=False, occlusions=False
    ) as fleet:
        if not fleet.wait_for_state(fleet.names, {"connected"}, 30.0 + count):
            raise RuntimeError(f"{count} vehicles: not all connected (see {run_dir})")
        for name in fleet.names:
            if "accepted" not in (reply := fleet.start(name)):
                raise RuntimeError(f"{name}: start not accepted: {reply} (see {run_dir})")
        if not fleet.wait_for_state(fleet.names, {"tracking"}, 30.0 + count):
            raise RuntimeError(f"{count} vehicles: not all took off (see {run_dir})")
        time.sleep(2.0)
        yield fleet


def hover_and_measure(
    run_dir: Path, count: int, window_s: float = 10.0, mocap_rate_hz: float = 200.0
) -> FleetMeasurement:
    """Take off ``count`` vehicles from one gateway, hover, and measure for ``window_s``."""
    with hovering(run_dir, count, mocap_rate_hz) as fleet:
        gateway = fleet.pids["gateway"]
        start, cpu_start = time.monotonic(), cpu_seconds(gateway)
        time.sleep(window_s)
        end, cpu_end = time.monotonic(), cpu_seconds(gateway)
        arrivals = [list(relay.arrivals) for relay in fleet.relays]
    logs = gateway_logs(run_dir, fleet.names)
    latencies: list[float] = []
    inside: list[float] = []
    reaching: list[float] = []
    stale = 0
    at_socket = LatencyHistogram()
    rates: dict[str, float] = {}
    for name, received in zip(fleet.names, arrivals, strict=True):
        rows, report = logs[name]
        boot = float(report["session_boot_s"])
        ticks = {
            int((r["t"] - boot) * 1000): (r["pose_capture"], r["t"] - r["pose_arrival"])
            for r in rows
            if r["rates"] is not None and r["pose_capture"] is not None
        }
        window = [(ms, t) for ms, t in received if start <= t < end]
        sent = [r["sent"] for r in rows if r.get("sent") is not None and start <= r["sent"] < end]
        rates[name] = (len(sent) - 1) / (sent[-1] - sent[0]) if len(sent) > 1 else 0.0
        matched = [(ticks[ms], t) for ms, t in window if ms in ticks]
        fresh = [(tick, t) for tick, t in matched if tick[1] <= POSE_TRIGGERED_S]
        stale += len(matched) - len(fresh)
        latencies += [t - tick[0] for tick, t in fresh]
        triggered = [
            r
            for r in rows
            if r.get("sent") is not None
            and r["pose_arrival"] is not None
            and start <= r["sent"] < end
            and r["t"] - r["pose_arrival"] <= POSE_TRIGGERED_S
        ]
        inside += [r["sent"] - r["pose_arrival"] for r in triggered]
        reaching += [r["pose_arrival"] - r["pose_capture"] for r in triggered if r["pose_capture"] is not None]
        at_socket.counts += LatencyHistogram.from_json(report["latency"]).counts
        at_socket.count += int(report["latency"]["count"])
        at_socket.max_s = max(at_socket.max_s, float(report["latency"]["max_s"]))
    return FleetMeasurement(
        count, end - start, latencies, rates, cpu_end - cpu_start, at_socket, inside, stale, reaching
    )
