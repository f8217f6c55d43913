"""A fleet shared by several gateways on loopback (docs/scale-out.md), for the topology tests and
bench/failover.py: a mesh of three Zenoh routers standing for three hosts, vehicle_sim behind
MAVProxy (the MAVLink router that lets every gateway hear the vehicle, as a lab's ground-station
radio serves several computers), mocap, and gateway configs with their ownership settings; a
watcher of who owns the vehicle and of what the vehicle heard. Every process stopped by its PID.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from stack.launch import ROOT, free_tcp_port, free_udp_ports, free_udp_run, started

ROUTER_LEASE_S = 0.3
"""The routers' lease: a gateway cut off from its routers knows it within this (docs/scale-out.md)."""
GATEWAY_LEASE_S = 0.4
"""The gateways' lease: the routers drop a silent gateway's token after this, later than it stops."""
GATEWAY_SYSID = 200


def mavproxy_executable() -> Path | None:
    """MAVProxy's script beside this Python, if it is installed (a test dependency)."""
    path = Path(sys.executable).parent / "mavproxy.py"
    return path if path.exists() else None


@contextmanager
def mavproxy(directory: Path, master: str, *options: str) -> Iterator[subprocess.Popen[bytes]]:
    """MAVProxy headless on ``master`` (e.g. ``udpin:127.0.0.1:14550``), its log, tlog and saved
    parameters in ``directory``; ``--out=udp:HOST:PORT`` options make it a router. Stopped by its PID."""
    executable = mavproxy_executable()
    if executable is None:
        raise FileNotFoundError("MAVProxy (mavproxy.py) is not installed in this environment")
    with (directory / "mavproxy.log").open("wb") as out:
        proxy = subprocess.Popen(
            [str(executable), f"--master={master}", "--non-interactive", "--daemon", "--nowait",
             f"--state-basedir={directory}", *options],
            stdout=out, stderr=subprocess.STDOUT, cwd=ROOT,
        )  # fmt: skip
        try:
            yield proxy
        finally:
            proxy.terminate()
            try:
                proxy.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proxy.kill()
                proxy.wait(timeout=5)


@dataclass(frozen=True)
class RouterMesh:
    """Three meshed routers (each connects to those before it): their processes and endpoints, in order."""

    processes: tuple[subprocess.Popen[bytes], ...]
    endpoints: tuple[str, ...]


@contextmanager
def router_mesh(directory: Path, lease_s: float = ROUTER_LEASE_S) -> Iterator[RouterMesh]:
    """Three routers on free loopback ports, logs in ``directory``, each announcing ``lease_s``."""
    endpoints = tuple(f"tcp/127.0.0.1:{free_tcp_port()}" for _ in range(3))
    with ExitStack() as stack:
        processes = []
        for i, endpoint in enumerate(endpoints):
            connect = [arg for earlier in endpoints[:i] for arg in ("--connect", earlier)]
            args = ["-m", "stack.router", "--listen", endpoint, *connect, "--lease-s", str(lease_s)]
            processes.append(stack.enter_context(started(args, directory / f"router{i + 1}.log")))
        yield RouterMesh(tuple(processes), endpoints)


@dataclass(frozen=True)
class VehicleLink:
    """The ports of the vehicle's MAVLink path: vehicle_sim's offboard link to MAVProxy, MAVProxy to each gateway."""

    offboard: int
    to_router: int
    gcs: int
    gcs_remote: int
    gateways: tuple[int, ...]

    @classmethod
    def free(cls, gateways: int, vehicles: int = 1) -> VehicleLink:
        """Free ports; vehicle i uses ``offboard + i`` and ``to_router + i`` (vehicle_sim's numbering)."""
        offboard, to_router = free_udp_run(vehicles), free_udp_run(vehicles)
        while to_router < offboard + vehicles and offboard < to_router + vehicles:  # the runs overlap
            to_router = free_udp_run(vehicles)
        taken = set(range(offboard, offboard + vehicles)) | set(range(to_router, to_router + vehicles))
        rest = [p for p in free_udp_ports(2 + gateways + len(taken)) if p not in taken][: 2 + gateways]
        return cls(offboard, to_router, rest[0], rest[1], tuple(rest[2:]))


def write_sim_config(path: Path, link: VehicleLink, routers: list[str], seed: int = 5, vehicles: int = 1) -> Path:
    """vehicle_sim with ``vehicles`` PX4s, 2 m apart; one vehicle also has a GCS link (a fleet none:
    its GCS ports would be numbered from a base too)."""
    gcs = f"gcs_port = {link.gcs}\ngcs_remote_port = {link.gcs_remote}" if vehicles == 1 else "gcs_link = false"
    path.write_text(
        f"""
[sim]
seed = {seed}
vehicles = {vehicles}
[mavlink]
offboard_port = {link.offboard}
offboard_remote_port = {link.to_router}
{gcs}
[zenoh]
mode = "client"
connect = {json.dumps(routers)}
"""
    )
    return path


def write_mocap_config(path: Path, routers: list[str], vehicles: int = 1) -> Path:
    bodies = "".join(f'[[bodies]]\nname = "vehicle{i + 1}"\n' for i in range(vehicles))
    path.write_text(f'[zenoh]\nmode = "client"\nconnect = {json.dumps(routers)}\n{bodies}')
    return path


def write_gateway_config(
    path: Path,
    gateway_id: str,
    component_id: int,
    role: str,
    port: int,
    routers: list[str],
    autostart: bool,
    lease_s: float = GATEWAY_LEASE_S,
    vehicles: int = 1,
) -> Path:
    """One gateway of the shared fleet: its id, MAVLink component, its routers, and ``role`` for
    vehicle1; with ``vehicles`` > 1 a fleet on one shared port, the roles alternating (vehicle2 gets
    the other role, and so on), so two gateways each own half and stand by for the rest."""
    other = "standby" if role == "primary" else "primary"
    if vehicles == 1:
        table = f'[vehicle]\nrole = "{role}"\n'
    else:
        table = "".join(
            f'[[vehicles]]\nname = "vehicle{i + 1}"\nlocal_port = {port}\nrole = "{role if i % 2 == 0 else other}"\n'
            for i in range(vehicles)
        )
    path.write_text(
        f"""{table}
[mavlink]
local_port = {port}
component_id = {component_id}
[zenoh]
connect = {json.dumps(routers)}
lease_s = {lease_s}
[ownership]
gateway_id = "{gateway_id}"
[mission]
autostart = {str(autostart).lower()}
laps = 20
"""
    )
    return path


@contextmanager
def vehicle_behind_router(directory: Path, link: VehicleLink, sim_config: Path, vehicles: int = 1) -> Iterator[None]:
    """vehicle_sim and, per vehicle, MAVProxy fanning its offboard link (vehicle i sends to
    ``link.to_router + i``) out to every gateway port."""
    outs = [f"--out=udp:127.0.0.1:{port}" for port in link.gateways]
    with ExitStack() as stack:
        stack.enter_context(started(["-m", "vehicle_sim", "--config", str(sim_config)], directory / "sim.log"))
        for i in range(vehicles):
            state = directory / f"mavproxy{i + 1}"
            state.mkdir(exist_ok=True)
            stack.enter_context(mavproxy(state, f"udpin:127.0.0.1:{link.to_router + i}", *outs))
        yield


class OwnershipWatch:
    """The owner's status (gateway/vehicle1/status), each standby's, and vehicle_sim's link report."""

    def __init__(self, session: zenoh.Session, vehicle: str = "vehicle1") -> None:
        self.vehicle = vehicle
        self.owner: dict[str, Any] = {}
        self.standby: dict[str, dict[str, Any]] = {}
        self._lock = threading.Lock()
        session.declare_subscriber(f"gateway/{vehicle}/status", self._on_owner)
        session.declare_subscriber(f"gateway/{vehicle}/standby/*", self._on_standby)
        self.session = session

    def _on_owner(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.owner = json.loads(sample.payload.to_bytes())

    def _on_standby(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.standby[str(sample.key_expr).rsplit("/", 1)[-1]] = json.loads(sample.payload.to_bytes())

    def owned_by(self, gateway: str, *states: str) -> bool:
        """Whether the newest owner status is ``gateway``'s (in one of ``states``, if given)."""
        with self._lock:
            ownership = self.owner.get("ownership", {})
            return ownership.get("gateway") == gateway and (not states or self.owner.get("state") in states)

    def standing(self, gateway: str) -> tuple[str | None, str | None]:
        """(standing, owner) from ``gateway``'s newest standby status."""
        with self._lock:
            ownership = self.standby.get(gateway, {}).get("ownership", {})
            return ownership.get("standing"), ownership.get("owner")

    def stands_by(self, gateway: str, owner: str) -> bool:
        """Whether ``gateway``'s newest standby status says it stands by for ``owner``."""
        return self.standing(gateway) == ("standby", owner)

    def forget(self) -> None:
        with self._lock:
            self.owner, self.standby = {}, {}

    def link(self) -> dict[str, Any]:
        """vehicle_sim's link report (setpoint sources, switches, handovers)."""
        for reply in self.session.get(f"sim/{self.vehicle}/link", timeout=5.0):
            if reply.ok is not None:
                report: dict[str, Any] = json.loads(reply.ok.payload.to_bytes())
                return report
        raise TimeoutError(f"vehicle_sim did not answer sim/{self.vehicle}/link")

    def command(self, name: str) -> dict[str, Any]:
        """A command to the vehicle's owner; its verdict."""
        request = json.dumps({"command": name})
        for reply in self.session.get(f"gateway/{self.vehicle}/cmd", payload=request, timeout=5.0):
            if reply.ok is not None:
                verdict: dict[str, Any] = json.loads(reply.ok.payload.to_bytes())
                return verdict
        raise TimeoutError(f"no owner answered {name}")
