"""Two gateways share one vehicle through a mesh of three Zenoh routers (docs/scale-out.md): one
owner at a time, a standby that takes over from a hold, no split brain. Real processes on
loopback: three routers standing for three hosts, vehicle_sim behind MAVProxy (the MAVLink router
that lets both gateways hear the vehicle), mocap, and the two gateways; gateway B reaches its
routers through relays the test can freeze (a partition, not a closed connection).

The phases: A flies; router 1 (A's and mocap's first router) dies and nobody drops the vehicle; A
is SIGKILLed and B takes over; A comes back and stays a standby; B is cut off from every router,
stops, and A takes over; B comes back and stays a standby; A's process freezes past its lease,
B takes over, and A, resumed, yields before it sends a setpoint. On a noisy 2-core machine it asserts
uniqueness and order, never timings: who owns the vehicle after each phase, and at the vehicle
(vehicle_sim's own count) exactly one change of setpoint source per handover, so never two
streamers at once.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from stack.launch import free_tcp_port, started, zenoh_client
from stack.shared_fleet import (
    GATEWAY_SYSID,
    OwnershipWatch,
    VehicleLink,
    router_mesh,
    vehicle_behind_router,
    write_gateway_config,
    write_mocap_config,
    write_sim_config,
)
from tests.support.mavproxy import require_mavproxy
from tests.support.tcp_relay import relay

pytestmark = pytest.mark.slow
A, B = ("gw-a", 191), ("gw-b", 192)


def _wait(predicate: Callable[[], bool], timeout_s: float, what: str, logs: list[Path]) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.05)
    tails = "\n".join(f"--- {p.name}\n" + "\n".join(p.read_text().splitlines()[-25:]) for p in logs if p.exists())
    pytest.fail(f"not within {timeout_s:.0f} s: {what}\n{tails}")


def test_one_owner_at_a_time_through_owner_death_router_death_and_a_partition(tmp_path: Path) -> None:
    require_mavproxy()
    relay2, relay3 = free_tcp_port(), free_tcp_port()
    link = VehicleLink.free(gateways=2)
    logs = [tmp_path / n for n in ("gateway_a.log", "gateway_b.log", "gateway_a2.log", "sim.log", "mavproxy.log")]
    with router_mesh(tmp_path) as mesh:
        routers = list(mesh.endpoints)
        r2, r3 = (int(e.rsplit(":", 1)[1]) for e in routers[1:])
        sim = write_sim_config(tmp_path / "sim.toml", link, [routers[2], routers[1]])
        mocap = write_mocap_config(tmp_path / "mocap.toml", routers[:2])
        cfg_a = write_gateway_config(tmp_path / "a.toml", *A, "primary", link.gateways[0], routers[:2], autostart=True)
        b_routers = [f"tcp/127.0.0.1:{relay2}", f"tcp/127.0.0.1:{relay3}"]  # through relays the test can freeze
        cfg_b = write_gateway_config(tmp_path / "b.toml", *B, "standby", link.gateways[1], b_routers, autostart=False)
        with relay(relay2, r2) as cut2, relay(relay3, r3) as cut3:
            session = zenoh_client(routers[2], wait_s=1.0)
            watch = OwnershipWatch(session)
            try:
                with (
                    vehicle_behind_router(tmp_path, link, sim),
                    started(["-m", "mocap", "--config", str(mocap)], tmp_path / "mocap.log"),
                    started(["-m", "gateway", "--config", str(cfg_b)], tmp_path / "gateway_b.log"),
                ):
                    with started(["-m", "gateway", "--config", str(cfg_a)], tmp_path / "gateway_a.log") as gateway_a:
                        _wait(lambda: watch.owned_by("gw-a", "tracking"), 60.0, "A flies the mission", logs)
                        assert watch.command("hold")["accepted"] == "hold"
                        _wait(lambda: watch.standing("gw-b") == ("standby", "gw-a"), 10.0, "B stands by for A", logs)
                        assert watch.link()["endpoint"].get("setpoint_source_switches", 0) == 0

                        # Router 1 dies: A and mocap move to router 2; nobody drops the vehicle.
                        mesh.processes[0].send_signal(signal.SIGKILL)
                        mesh.processes[0].wait(timeout=5)
                        time.sleep(3.0)
                        watch.forget()
                        _wait(lambda: watch.owned_by("gw-a", "hold"), 5.0, "A still owns and holds", logs)
                        _wait(lambda: watch.standing("gw-b") == ("standby", "gw-a"), 5.0, "B still stands by", logs)
                        assert watch.link()["endpoint"].get("setpoint_source_switches", 0) == 0

                        # A is killed: B takes over from a hold.
                        gateway_a.send_signal(signal.SIGKILL)
                        gateway_a.wait(timeout=5)
                    _wait(lambda: watch.owned_by("gw-b", "hold"), 10.0, "B took over and holds", logs)
                    time.sleep(1.2)  # A's last setpoint leaves the vehicle's one-second window
                    first = watch.link()
                    assert first["endpoint"]["setpoint_source_switches"] == 1
                    assert first["setpoint_sources"] == [[GATEWAY_SYSID, B[1]]]

                    # A comes back (not autostarting): B's claim is newer, so A stands by.
                    cfg_a.write_text(cfg_a.read_text().replace("autostart = true", "autostart = false"))
                    with started(["-m", "gateway", "--config", str(cfg_a)], tmp_path / "gateway_a2.log") as gateway_a2:
                        _wait(
                            lambda: watch.standing("gw-a") == ("standby", "gw-b"), 15.0, "A is back as a standby", logs
                        )
                        time.sleep(2.0)
                        assert watch.owned_by("gw-b", "hold")
                        assert watch.link()["endpoint"]["setpoint_source_switches"] == 1

                        # B is cut off from both its routers: it stops, A takes over.
                        cut2.freeze()
                        cut3.freeze()
                        _wait(lambda: watch.owned_by("gw-a", "hold"), 10.0, "A took over from the cut-off B", logs)
                        time.sleep(1.2)
                        cut_off = watch.link()
                        cut2.thaw()
                        cut3.thaw()
                        _wait(
                            lambda: watch.standing("gw-b") == ("standby", "gw-a"), 20.0, "B is back as a standby", logs
                        )
                        time.sleep(2.0)
                        assert watch.owned_by("gw-a", "hold")
                        last = watch.link()

                        # A's process freezes past its lease (SIGSTOP): the routers drop its token, B
                        # takes over; A, resumed, yields before it sends anything.
                        gateway_a2.send_signal(signal.SIGSTOP)
                        try:
                            _wait(lambda: watch.owned_by("gw-b", "hold"), 10.0, "B took over from the frozen A", logs)
                            time.sleep(1.0)
                        finally:
                            gateway_a2.send_signal(signal.SIGCONT)
                        _wait(
                            lambda: watch.standing("gw-a") == ("standby", "gw-b"), 15.0, "A resumed as a standby", logs
                        )
                        time.sleep(1.2)
                        frozen = watch.link()
            finally:
                session.close()
    assert cut_off["endpoint"]["setpoint_source_switches"] == 2, cut_off["endpoint"]
    assert cut_off["setpoint_sources"] == [[GATEWAY_SYSID, A[1]]]
    assert last["endpoint"]["setpoint_source_switches"] == 2, "B streamed again after it came back"
    assert last["setpoint_sources"] == [[GATEWAY_SYSID, A[1]]]
    assert "ownership lost: cut off from every Zenoh router" in (tmp_path / "gateway_b.log").read_text()
    assert frozen["endpoint"]["setpoint_source_switches"] == 3, "the resumed A streamed beside B"
    assert frozen["setpoint_sources"] == [[GATEWAY_SYSID, B[1]]]
    assert "ownership lost: the gateway stalled" in (tmp_path / "gateway_a2.log").read_text()


def test_two_gateways_each_own_half_a_fleet_and_the_survivor_takes_the_other_half(tmp_path: Path) -> None:
    """A fleet of two split between two gateways on one shared port each (vehicles told apart by
    system id): A owns vehicle1 and stands by for vehicle2, B the reverse. A dies: B takes vehicle1
    over and vehicle2 never notices; A comes back a standby for both."""
    require_mavproxy()
    link = VehicleLink.free(gateways=2, vehicles=2)
    logs = [tmp_path / n for n in ("gateway_a.log", "gateway_b.log", "gateway_a2.log", "sim.log")]
    with router_mesh(tmp_path) as mesh:
        routers = list(mesh.endpoints)
        sim = write_sim_config(tmp_path / "sim.toml", link, routers[1:], vehicles=2)
        mocap = write_mocap_config(tmp_path / "mocap.toml", routers[:2], vehicles=2)
        cfg_a = write_gateway_config(
            tmp_path / "a.toml", *A, "primary", link.gateways[0], routers[:2], autostart=True, vehicles=2
        )
        cfg_b = write_gateway_config(
            tmp_path / "b.toml", *B, "standby", link.gateways[1], routers[1:], autostart=True, vehicles=2
        )
        session = zenoh_client(routers[2], wait_s=1.0)
        one, two = OwnershipWatch(session, "vehicle1"), OwnershipWatch(session, "vehicle2")
        try:
            with (
                vehicle_behind_router(tmp_path, link, sim, vehicles=2),
                started(["-m", "mocap", "--config", str(mocap)], tmp_path / "mocap.log"),
                started(["-m", "gateway", "--config", str(cfg_b)], tmp_path / "gateway_b.log"),
            ):
                with started(["-m", "gateway", "--config", str(cfg_a)], tmp_path / "gateway_a.log") as gateway_a:
                    _wait(lambda: one.owned_by("gw-a", "tracking"), 60.0, "A flies vehicle1", logs)
                    _wait(lambda: two.owned_by("gw-b", "tracking"), 60.0, "B flies vehicle2", logs)
                    assert one.command("hold")["accepted"] == "hold"
                    assert two.command("hold")["accepted"] == "hold"
                    _wait(
                        lambda: one.stands_by("gw-b", "gw-a") and two.stands_by("gw-a", "gw-b"),
                        10.0,
                        "both stand by",
                        logs,
                    )
                    gateway_a.send_signal(signal.SIGKILL)
                    gateway_a.wait(timeout=5)
                _wait(lambda: one.owned_by("gw-b", "hold"), 10.0, "B took vehicle1 over", logs)
                cfg_a.write_text(cfg_a.read_text().replace("autostart = true", "autostart = false"))
                with started(["-m", "gateway", "--config", str(cfg_a)], tmp_path / "gateway_a2.log"):
                    _wait(
                        lambda: one.stands_by("gw-a", "gw-b") and two.stands_by("gw-a", "gw-b"),
                        15.0,
                        "A is back as a standby for both",
                        logs,
                    )
                    time.sleep(2.0)
                    assert one.owned_by("gw-b", "hold") and two.owned_by("gw-b", "hold")
                    first, second = one.link(), two.link()
        finally:
            session.close()
    assert first["endpoint"]["setpoint_source_switches"] == 1, first["endpoint"]
    assert first["setpoint_sources"] == [[GATEWAY_SYSID, B[1]]]
    assert second["endpoint"].get("setpoint_source_switches", 0) == 0, second["endpoint"]
    assert second["setpoint_sources"] == [[GATEWAY_SYSID, B[1]]]
