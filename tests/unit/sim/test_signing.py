"""MAVLink 2 signing as PX4 does it: sign everything, accept only signed input but PX4's exceptions."""

from __future__ import annotations

import numpy as np
from pymavlink.dialects.v20 import common as mav

from tests.support.mav_peer import Harness, MavPeer
from vehicle_sim.model import preset
from vehicle_sim.sim import OFFBOARD_LINK, SimSettings, Simulation, VehicleSpec

KEY = bytes(range(32))
NOW_10US = 60_000_000_000  # any consistent wall clock, in 10 us units since 2015


def _signed_harness() -> Harness:
    spec = VehicleSpec("vehicle1", preset("iris"), np.zeros(3), 1, 14580, ("127.0.0.1", 14540))
    sim = Simulation([spec], SimSettings(signing_key=KEY), 0.0, signing_clock_10us=lambda: NOW_10US)
    return Harness(sim, MavPeer(sim))


def _sign(peer: MavPeer, key: bytes, link_id: int = 0) -> None:
    s = peer.codec.signing
    s.secret_key, s.sign_outgoing, s.link_id, s.timestamp = key, True, link_id, NOW_10US + 1


def test_signed_peer_is_obeyed_and_replies_are_signed() -> None:
    h = _signed_harness()
    _sign(h.peer, KEY)
    h.run(0.1)
    h.peer.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0, now=h.t)
    h.run(1.1)
    assert h.acks(mav.MAV_CMD_DO_SET_MODE) == [0]
    assert h.last_heartbeat().custom_mode == 6 << 16
    raw = h.sim.vehicles[0].endpoint.links[0].codec
    assert raw.signing.sign_outgoing


def test_unsigned_and_wrongly_signed_commands_are_ignored() -> None:
    h = _signed_harness()
    h.run(0.1)
    h.peer.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0, now=h.t)  # unsigned
    other = MavPeer(h.sim, sysid=246)
    _sign(other, bytes(32 * [7]))
    other.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0, now=h.t)  # signed with the wrong key
    h.run(1.1)
    endpoint = h.sim.vehicles[0].endpoint
    assert endpoint.intended.name == "POSCTL"
    assert endpoint.counters["rejected_unsigned"] == 2
    assert endpoint.counters["messages_in"] == 1  # the harness' unsigned GCS heartbeat at t = 1 s


def test_unsigned_heartbeat_is_accepted() -> None:
    h = _signed_harness()
    h.run(1.1)
    assert h.sim.vehicles[0].endpoint.last_gcs_heartbeat_s == 1.0


def test_outgoing_frames_carry_a_signature() -> None:
    h = _signed_harness()
    h.sim.advance(0.01)
    frames = [data for _, link, data, _ in h.sim.datagrams_to_send(0.01) if link == OFFBOARD_LINK]
    assert frames and all(f[0] == 0xFD and f[2] & 0x01 for f in frames)  # MAVLink 2, incompat flag SIGNED


def test_setup_signing_is_refused_while_armed_and_clears_the_key_when_disarmed() -> None:
    h = _signed_harness()
    _sign(h.peer, KEY)
    h.run(0.1)
    endpoint = h.sim.vehicles[0].endpoint
    endpoint.armed = True
    h.peer.send(h.peer.codec.setup_signing_encode(1, 1, [0] * 32, 0), h.t)
    h.run(0.1)
    assert endpoint.counters["setup_signing_refused_armed"] == 1
    endpoint.armed = False
    h.peer.send(h.peer.codec.setup_signing_encode(1, 1, [0] * 32, 0), h.t)
    h.run(0.1)
    assert endpoint.counters["setup_signing_applied"] == 1
    assert endpoint.links[0].codec.signing.secret_key is None
    assert not any(a.command == 256 for a in h.peer.of_type("COMMAND_ACK"))  # SETUP_SIGNING is never ACKed
