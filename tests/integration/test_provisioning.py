"""SETUP_SIGNING from the gateway's provisioner to vehicle_sim, in memory on a virtual clock."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gateway import provision
from gateway.keygen import write_key_file
from gateway.provisioning import Phase, SigningProvisioner
from vehicle_sim.model import preset
from vehicle_sim.sim import OFFBOARD_LINK, SimSettings, Simulation, VehicleSpec

KEY = bytes(range(7, 39))
WALL = 60_000_000_000
GATEWAY = ("127.0.0.1", 14540)


def _exchange(sim: Simulation, core: SigningProvisioner, seconds: float = 8.0) -> list[bytes]:
    sent: list[bytes] = []
    t = 0.0
    while core.outcome is None and t < seconds:
        t = round(t + 0.01, 3)
        sim.advance(t)
        for _, link, data, _ in sim.datagrams_to_send(t):
            if link == OFFBOARD_LINK:
                core.receive_datagram(data, t)
        if t >= core.get_timer():
            core.handle_timer(t)
        for frame in core.datagrams_to_send():
            sent.append(frame)
            sim.receive_datagram(0, OFFBOARD_LINK, frame, GATEWAY, t)
    return sent


def _sim(key: bytes | None = None) -> Simulation:
    spec = VehicleSpec("vehicle1", preset("iris"), np.zeros(3), 1, 14580, GATEWAY)
    return Simulation([spec], SimSettings(signing_key=key), 0.0, signing_clock_10us=lambda: WALL)


def test_a_disarmed_vehicle_without_a_key_is_provisioned_and_then_signs() -> None:
    sim = _sim()
    core = SigningProvisioner(KEY, 1, 0.0, WALL)
    sent = _exchange(sim, core)
    assert core.outcome is not None and core.outcome.phase is Phase.PROVISIONED, core.outcome
    assert len(sent) == 1 and sim.vehicles[0].endpoint.counters["setup_signing_applied"] == 1
    sim.advance(9.0)
    frames = [d for _, link, d, _ in sim.datagrams_to_send(9.0) if link == OFFBOARD_LINK]
    assert frames and all(f[2] & 0x01 for f in frames)  # everything the vehicle sends is signed now


def test_an_armed_vehicle_is_refused_and_never_sent_the_key() -> None:
    sim = _sim()
    sim.vehicles[0].endpoint.armed = True
    core = SigningProvisioner(KEY, 1, 0.0, WALL)
    assert _exchange(sim, core) == []
    assert core.outcome is not None and core.outcome.phase is Phase.REFUSED and "armed" in core.outcome.reason


def test_a_vehicle_already_signing_with_the_key_needs_nothing_sent() -> None:
    core = SigningProvisioner(KEY, 1, 0.0, WALL)
    assert _exchange(_sim(KEY), core) == []
    assert core.outcome is not None and core.outcome.phase is Phase.PROVISIONED and "already" in core.outcome.reason


def test_a_silent_vehicle_fails_after_the_timeout() -> None:
    core = SigningProvisioner(KEY, 7, 0.0, WALL, timeout_s=2.0)  # no system 7 on this link
    _exchange(_sim(), core)
    assert core.outcome is not None and core.outcome.phase is Phase.FAILED and "no heartbeat" in core.outcome.reason


def test_the_command_refuses_a_link_not_marked_trusted(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_key_file(tmp_path / "key.bin")
    config = tmp_path / "gateway.toml"
    config.write_text('[mavlink]\nsigning_key_file = "key.bin"\n')
    assert provision.main(["--config", str(config)]) == 2
    assert "not marked trusted" in capsys.readouterr().err
