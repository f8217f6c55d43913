"""Seeded fuzz inputs built on the real message sets: MAVLink datagrams from pymavlink's common
dialect (every message, random field values, signed or not, then mutated) and pose payloads in
every wire form (valid ones from mocap's encoders, then mutated), for the receive-path fuzz tests."""

from __future__ import annotations

import json
import math
import random
import struct
from collections import Counter
from collections.abc import Iterator

import numpy as np
from pymavlink.dialects.v20 import common as mav

from gateway.ingest import IngestSettings, PoseIngest
from gateway.mavlink_session import MavlinkSession
from gateway.pose_wire import NATIVE_ENCODING as GATEWAY_NATIVE
from gateway.provisioning import SigningProvisioner
from mocap.errors import PoseDecodeError
from mocap.frames import WorldFrame
from mocap.pose import PoseSample
from mocap.wire import JSON_ENCODING, NATIVE_ENCODING, decode_pose, encode_cdr, encode_json, encode_native
from vehicle_sim.autopilot.px4 import Px4Endpoint

_INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1), "uint8_t": (0, 2**8 - 1), "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1), "int32_t": (-(2**31), 2**31 - 1), "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1), "uint64_t": (0, 2**64 - 1), "uint8_t_mavlink_version": (0, 255),
}  # fmt: skip
_MESSAGES = sorted(mav.mavlink_map.values(), key=lambda c: c.id)
_SPECIAL_FLOATS = (0.0, -0.0, math.inf, -math.inf, math.nan, 1e38, -1e38, 1e-45)


def _value(rng: random.Random, kind: str, length: int) -> object:
    if kind == "char":
        return bytes(rng.randrange(256) for _ in range(rng.randint(0, max(1, length))))
    if kind in ("float", "double"):
        one = (lambda: rng.choice(_SPECIAL_FLOATS)) if rng.random() < 0.1 else (lambda: rng.uniform(-1e4, 1e4))
        return [one() for _ in range(length)] if length else one()
    low, high = _INT_RANGES[kind]
    return [rng.randint(low, high) for _ in range(length)] if length else rng.randint(low, high)


def random_message(rng: random.Random) -> object:
    """One message of a random type of the common dialect with random field values."""
    cls = rng.choice(_MESSAGES)
    values = [_value(rng, kind, cls.array_lengths[cls.orders[i]]) for i, kind in enumerate(cls.fieldtypes)]
    return cls(*values)


def _frame(rng: random.Random, sysid: int, key: bytes | None) -> bytes:
    codec = mav.MAVLink(None, srcSystem=sysid, srcComponent=rng.choice((1, 191, 190, 0)))
    codec.seq = rng.randrange(256)
    if key is not None:
        codec.signing.secret_key, codec.signing.sign_outgoing = key, True
        codec.signing.timestamp = rng.randrange(1, 2**48)
        codec.signing.link_id = rng.randrange(256)
    try:
        return bytes(random_message(rng).pack(codec))  # type: ignore[attr-defined]
    except (struct.error, OverflowError, ValueError, TypeError):
        return bytes(codec.heartbeat_encode(6, 8, 0, 0, 0).pack(codec))


def _mutate(rng: random.Random, data: bytes) -> bytes:
    out = bytearray(data)
    how = rng.randrange(6)
    if how == 0 and out:  # flip bits
        for _ in range(rng.randint(1, 4)):
            out[rng.randrange(len(out))] ^= 1 << rng.randrange(8)
    elif how == 1 and len(out) > 1:  # truncate
        del out[rng.randrange(1, len(out)) :]
    elif how == 2:  # a wrong length byte
        if len(out) > 1:
            out[1] = rng.randrange(256)
    elif how == 3:  # garbage around it
        out = bytearray(rng.randbytes(rng.randint(0, 16))) + out + bytearray(rng.randbytes(rng.randint(0, 16)))
    elif how == 4 and len(out) > 3:  # incompat flags
        out[2] = rng.randrange(256)
    else:  # pure noise
        out = bytearray(rng.randbytes(rng.randint(0, 300)))
    return bytes(out)


def mavlink_datagrams(seed: int, count: int, target_sysid: int = 1, key: bytes | None = None) -> Iterator[bytes]:
    """``count`` datagrams: valid frames (a third from ``target_sysid``, some signed with ``key``
    or a wrong key), several frames in one datagram, and mutations of all of those."""
    rng = random.Random(seed)
    wrong = bytes(32)
    for _ in range(count):
        frames = []
        for _ in range(rng.choice((1, 1, 1, 2, 3))):
            sysid = target_sysid if rng.random() < 0.34 else rng.randrange(256)
            signing = rng.choice((None, key, wrong)) if key is not None else rng.choice((None, None, wrong))
            frames.append(_frame(rng, sysid, signing))
        data = b"".join(frames)
        yield data if rng.random() < 0.4 else _mutate(rng, data)


def _pose(rng: random.Random) -> PoseSample:
    q = np.array([rng.gauss(0, 1) for _ in range(4)])
    q = q / (np.linalg.norm(q) or 1.0)
    return PoseSample(
        "body",
        rng.randrange(2**32),
        rng.randrange(0, 2**31 * 10**9),  # within ROS Time, so the CDR form can carry it
        np.array([rng.uniform(-100, 100) for _ in range(3)]),
        q,
        rng.choice(list(WorldFrame)),
        rng.random() < 0.9,
        rng.random() < 0.5,
        rng.randrange(256),
    )


def _hostile_json(rng: random.Random) -> bytes:
    choices: list[object] = [
        {"v": 1, "seq": -1, "t_ns": "soon", "frame": "z_up", "p": [0, 0], "q": [1, 0, 0, 0]},
        {"v": 1, "seq": 1, "t_ns": 10**30, "frame": "mars", "p": [1, 2, 3], "q": [1, 0, 0, 0]},
        {"v": True, "seq": 1.5, "t_ns": 1, "frame": 1, "p": None, "q": {}},
        [1, 2, 3],
        "pose",
        None,
    ]
    doc = rng.choice(choices)
    text = json.dumps(doc)
    if rng.random() < 0.3:
        depth = rng.randint(100, 100_000)
        text = "[" * depth + "]" * (depth if rng.random() < 0.5 else 0)
    return text.encode()


def pose_payloads(seed: int, count: int) -> Iterator[tuple[str, bytes]]:
    """``count`` (form, payload) pairs, form one of native, json, cdr: valid poses, hostile JSON
    documents and deep nesting, and mutations of valid payloads."""
    rng = random.Random(seed)
    encoders = {"native": encode_native, "json": encode_json, "cdr": encode_cdr}
    for _ in range(count):
        form = rng.choice(tuple(encoders))
        if form == "json" and rng.random() < 0.2:
            yield form, _hostile_json(rng)
            continue
        data = encoders[form](_pose(rng))
        yield form, data if rng.random() < 0.3 else _mutate(rng, data)


# -- the receive paths under test ---------------------------------------------------------------

KEY = bytes(range(32))
WALL_CLOCK_10US = 60_000_000_000  # 2034: far past 2015, as a real clock is


def fuzz_gateway_session(count: int, seed: int, signed: bool) -> Counter[str]:
    """Datagrams into the gateway's MavlinkSession; its counters (an exception fails the caller)."""
    session = MavlinkSession(1, 0.0, signing_key=KEY if signed else None, wall_clock_10us=lambda: WALL_CLOCK_10US)
    for i, data in enumerate(mavlink_datagrams(seed, count, key=KEY if signed else None)):
        session.receive_datagram(data, i * 1e-3)
        while session.next_event() is not None:
            pass
        if i % 64 == 0:
            session.handle_timer(i * 1e-3)
            session.datagrams_to_send(i * 1e-3)
    return session.counters


def fuzz_vehicle_endpoint(count: int, seed: int, signed: bool) -> Counter[str]:
    """Datagrams into vehicle_sim's PX4 endpoint on its offboard link; its counters."""
    endpoint = Px4Endpoint(1, [("offboard", True, ("127.0.0.1", 1))], 0.0, signing_key=KEY if signed else None,
                           wall_clock_10us=lambda: WALL_CLOCK_10US)  # fmt: skip
    for i, data in enumerate(mavlink_datagrams(seed, count, target_sysid=200, key=KEY if signed else None)):
        now = i * 1e-3
        endpoint.receive_datagram(0, data, ("127.0.0.1", 2), now)
        if i % 16 == 0:
            endpoint.handle_timer(now)
            endpoint.datagrams_to_send()
    return endpoint.counters


def fuzz_provisioner(count: int, seed: int) -> str:
    """Datagrams into the gateway's SETUP_SIGNING exchange; the phase it ended in."""
    provisioner = SigningProvisioner(KEY, 1, 0.0, WALL_CLOCK_10US, timeout_s=1e9)
    for i, data in enumerate(mavlink_datagrams(seed, count, key=KEY)):
        provisioner.receive_datagram(data, i * 1e-3)
    return str(provisioner.phase)


def fuzz_gateway_ingest(count: int, seed: int) -> Counter[str]:
    """Payloads into the gateway's PoseIngest in their forms' encodings; accepted/rejected counts."""
    encodings = {"native": GATEWAY_NATIVE, "json": "application/json", "cdr": "application/cdr"}
    ingest = PoseIngest(IngestSettings(shared_clock=False))
    outcomes: Counter[str] = Counter()
    for i, (form, data) in enumerate(pose_payloads(seed, count)):
        result = ingest.receive(data, encodings[form], i * 1e-3)
        outcomes[type(result).__name__] += 1
    return outcomes


def fuzz_mocap_decoder(count: int, seed: int) -> Counter[str]:
    """Payloads into mocap.wire.decode_pose; only PoseDecodeError may come out of it."""
    encodings = {"native": NATIVE_ENCODING, "json": JSON_ENCODING, "cdr": "application/cdr"}
    outcomes: Counter[str] = Counter()
    for form, data in pose_payloads(seed, count):
        try:
            decode_pose("body", data, encodings[form])
            outcomes["decoded"] += 1
        except PoseDecodeError:
            outcomes["refused"] += 1
    return outcomes
