"""Benchmark a standby gateway's takeover: the owner SIGKILLed again and again, real processes on loopback.

Three meshed Zenoh routers (lease 0.3 s), vehicle_sim behind MAVProxy (the MAVLink router both
gateways hear the vehicle through), mocap at 200 Hz, and two gateways (lease 0.4 s, stack/shared_fleet.py):
the owner holds the vehicle in the air, the other stands by. Each round SIGKILLs the owner,
waits for the standby to hold the vehicle, restarts the killed gateway (it comes back a standby)
and swaps their parts. Measured at the vehicle (vehicle_sim's record of setpoint handovers, on
its clock, the host's monotonic one) and from its truth:

  takeover_s_p50, takeover_s_p99   from the kill to the new owner's first setpoint at the vehicle
  setpoint_gap_s_max               the longest silence between the old owner's last setpoint and
                                   the new owner's first
  excursion_m_max                  the vehicle's largest distance, over the 3 s after a kill, from
                                   where it was at the kill
  kills                            the rounds measured

Goal (issue 16): takeover p99 <= 0.5 s, excursion <= 5 cm, before PX4's COM_OF_LOSS_T (1 s) fires.
Run: python bench/failover.py [--kills 20]
"""

from __future__ import annotations

import argparse
import functools
import os
import platform
import signal
import sys
import tempfile
import time
from collections.abc import Callable
from contextlib import ExitStack
from pathlib import Path

import numpy as np

from mocap.wire import TRUTH_KEY
from stack.bench_output import emitter
from stack.launch import TruthRecorder, started, unwind_on_sigterm, zenoh_client
from stack.shared_fleet import (
    GATEWAY_LEASE_S,
    GATEWAY_SYSID,
    ROUTER_LEASE_S,
    OwnershipWatch,
    VehicleLink,
    mavproxy_executable,
    router_mesh,
    vehicle_behind_router,
    write_gateway_config,
    write_mocap_config,
    write_sim_config,
)

_emit = emitter("failover")
GATEWAYS = (("gw-a", 191), ("gw-b", 192))
EXCURSION_WINDOW_S = 3.0


def _wait(predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.02)
    raise TimeoutError(f"not within {timeout_s:.0f} s: {what}")


def main(argv: list[str] | None = None) -> int:
    """Kill the owner ``--kills`` times and print the takeover figures."""
    unwind_on_sigterm()
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--kills", type=int, default=20, help="owner kills to measure")
    args = parser.parse_args(argv)
    if mavproxy_executable() is None:
        print("bench/failover.py: needs MAVProxy (the test extras: make .venv/.installed-test)", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as name:
        takeovers, gaps, excursions = _run(Path(name), args.kills)
    context = {
        "kills": len(takeovers),
        "router_lease_s": ROUTER_LEASE_S,
        "gateway_lease_s": GATEWAY_LEASE_S,
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
    }
    _emit("owner-sigkill", "takeover_s_p50", float(np.percentile(takeovers, 50)), "s", **context)
    _emit("owner-sigkill", "takeover_s_p99", float(np.percentile(takeovers, 99)), "s", **context)
    _emit("owner-sigkill", "setpoint_gap_s_max", float(np.max(gaps)), "s", **context)
    _emit("owner-sigkill", "excursion_m_max", float(np.max(excursions)), "m", **context)
    return 0


def _run(directory: Path, kills: int) -> tuple[list[float], list[float], list[float]]:
    link = VehicleLink.free(gateways=2)
    takeovers: list[float] = []
    gaps: list[float] = []
    excursions: list[float] = []
    with router_mesh(directory) as mesh, ExitStack() as stack:
        routers = list(mesh.endpoints)
        sim = write_sim_config(directory / "sim.toml", link, routers[1:])
        mocap = write_mocap_config(directory / "mocap.toml", routers[:2])
        configs = [
            write_gateway_config(directory / f"{gw}.toml", gw, compid, role, port, order, autostart)
            for (gw, compid), role, port, order, autostart in zip(
                GATEWAYS,
                ("primary", "standby"),
                link.gateways,
                (routers[:2], routers[1:]),
                (True, False),
                strict=True,
            )
        ]
        session = zenoh_client(routers[2], wait_s=1.0)
        stack.callback(session.close)
        watch = OwnershipWatch(session)
        truth = TruthRecorder()
        session.declare_subscriber(TRUTH_KEY, truth.on_sample)
        stack.enter_context(vehicle_behind_router(directory, link, sim))
        stack.enter_context(started(["-m", "mocap", "--config", str(mocap)], directory / "mocap.log"))
        processes = {
            gw: stack.enter_context(started(["-m", "gateway", "--config", str(cfg)], directory / f"{gw}-0.log"))
            for (gw, _), cfg in zip(GATEWAYS, configs, strict=True)
        }
        owner, standby = GATEWAYS
        _wait(lambda: watch.owned_by(owner[0], "tracking"), 60.0, f"{owner[0]} flies")
        watch.command("hold")
        for cfg in configs:  # a gateway restarted after its kill comes back a standby, never autostarting
            cfg.write_text(cfg.read_text().replace("autostart = true", "autostart = false"))
        for round_ in range(kills):
            old, new = owner[0], standby[0]
            _wait(functools.partial(watch.owned_by, old, "hold"), 15.0, f"{old} holds")
            _wait(functools.partial(watch.stands_by, new, old), 15.0, f"{new} stands by")
            time.sleep(1.0)
            killed_at = time.monotonic()
            processes[owner[0]].send_signal(signal.SIGKILL)
            processes[owner[0]].wait(timeout=5)
            _wait(functools.partial(watch.owned_by, new, "hold"), 10.0, f"{new} took over")
            time.sleep(EXCURSION_WINDOW_S)
            handover = next(
                h
                for h in reversed(watch.link()["setpoint_handovers"])
                if h["to"] == [GATEWAY_SYSID, standby[1]] and h["t"] > killed_at
            )
            takeovers.append(handover["t"] - killed_at)
            gaps.append(handover["gap_s"])
            after = truth.between(killed_at, killed_at + EXCURSION_WINDOW_S)
            if len(after) == 0:
                raise RuntimeError(f"no truth recorded after kill {round_ + 1}: is vehicle_sim publishing?")
            excursions.append(float(np.max(np.linalg.norm(after - after[0], axis=1))))
            config = configs[GATEWAYS.index(owner)]
            log = directory / f"{owner[0]}-{round_ + 1}.log"
            processes[owner[0]] = stack.enter_context(started(["-m", "gateway", "--config", str(config)], log))
            print(
                f"kill {round_ + 1}: {owner[0]} -> {standby[0]} in {takeovers[-1]:.3f} s, gap {gaps[-1]:.3f} s",
                file=sys.stderr,
            )
            owner, standby = standby, owner
    return takeovers, gaps, excursions


if __name__ == "__main__":
    sys.exit(main())
