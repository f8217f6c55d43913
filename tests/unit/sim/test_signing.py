"""MAVLink 2 signing as PX4 does it: sign everything, accept only signed input but PX4's exceptions."""

from __future__ import annotations

import numpy as np
from pymavlink.dialects.v20 import common as mav

from tests.support.mav_peer import Harness, MavPeer, px4_of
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
    raw = px4_of(h.sim).links[0].codec
    assert raw.signing.sign_outgoing


def test_unsigned_and_wrongly_signed_commands_are_ignored() -> None:
    h = _signed_harness()
    h.run(0.1)
    h.peer.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0, now=h.t)  # unsigned
    other = MavPeer(h.sim, sysid=246)
    _sign(other, bytes(32 * [7]))
    other.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0, now=h.t)  # signed with the wrong key
    h.run(1.1)
    endpoint = px4_of(h.sim)
    assert endpoint.intended.name == "POSCTL"
    assert endpoint.counters["signing_rejected:unsigned"] == 1
    assert endpoint.counters["signing_rejected:bad_signature"] == 1
    assert endpoint.counters["messages_in"] == 1  # the harness' unsigned GCS heartbeat at t = 1 s


def test_unsigned_heartbeat_is_accepted() -> None:
    h = _signed_harness()
    h.run(1.1)
    assert px4_of(h.sim).last_gcs_heartbeat_s == 1.0


def test_outgoing_frames_carry_a_signature() -> None:
    h = _signed_harness()
    h.sim.advance(0.01)
    frames = [data for _, link, data, _ in h.sim.datagrams_to_send(0.01) if link == OFFBOARD_LINK]
    assert frames and all(f[0] == 0xFD and f[2] & 0x01 for f in frames)  # MAVLink 2, incompat flag SIGNED


def test_setup_signing_is_refused_while_armed_and_clears_the_key_when_disarmed() -> None:
    h = _signed_harness()
    _sign(h.peer, KEY)
    h.run(0.1)
    endpoint = px4_of(h.sim)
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


def _forged_far_future(peer: MavPeer) -> bytes:
    """A SET_MODE command signed with the wrong key and stamped a year ahead."""
    forger = MavPeer(peer.sim)
    s = forger.codec.signing
    s.secret_key, s.sign_outgoing, s.link_id, s.timestamp = bytes(32 * [9]), True, 0, NOW_10US + 3_153_600_000_000
    message = forger.codec.command_long_encode(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)
    return bytes(message.pack(forger.codec))


def test_a_forged_far_future_frame_changes_nothing_and_the_next_signed_frame_is_taken() -> None:
    h = _signed_harness()
    _sign(h.peer, KEY)
    h.run(0.1)
    h.peer.send_raw(_forged_far_future(h.peer), h.t)  # same sysid/compid/link as the real peer
    h.run(0.1)
    endpoint = px4_of(h.sim)
    assert endpoint.counters["signing_rejected:bad_signature"] == 1
    assert endpoint.intended.name == "POSCTL"
    h.peer.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0, now=h.t)  # the legitimate peer, stamped now
    h.run(1.1)
    assert h.acks(mav.MAV_CMD_DO_SET_MODE) == [0]
    assert endpoint.intended.name == "OFFBOARD"


def test_a_replayed_signed_frame_is_refused() -> None:
    h = _signed_harness()
    _sign(h.peer, KEY)
    h.run(0.1)
    message = h.peer.codec.command_long_encode(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)
    frame = bytes(message.pack(h.peer.codec))
    h.peer.send_raw(frame, h.t)
    h.peer.send_raw(frame, h.t)
    h.run(0.1)
    endpoint = px4_of(h.sim)
    assert endpoint.counters["signing_rejected:replayed"] == 1
    assert h.acks(mav.MAV_CMD_DO_SET_MODE) == [0]


def test_outgoing_stamps_follow_the_wall_clock() -> None:
    clock = [NOW_10US]
    spec = VehicleSpec("vehicle1", preset("iris"), np.zeros(3), 1, 14580, ("127.0.0.1", 14540))
    sim = Simulation([spec], SimSettings(signing_key=KEY), 0.0, signing_clock_10us=lambda: clock[0])

    def stamps(now: float) -> list[int]:
        sim.advance(now)
        out = [d for _, link, d, _ in sim.datagrams_to_send(now) if link == OFFBOARD_LINK]
        return [int.from_bytes(d[-12:-6], "little") for d in out]

    first = stamps(0.01)
    clock[0] += 600 * 100_000  # ten minutes later on the wall clock
    later = stamps(1.01)
    assert first and later and min(later) >= clock[0] > max(first)
    assert first == sorted(set(first))  # strictly increasing within one wall-clock tick
