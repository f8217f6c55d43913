"""The fixed-layout decoder agrees with pymavlink's own decoder field for field, refuses a frame
whose CRC is wrong, and reads trimmed and longer payloads as the MAVLink spec says; the encoder
gives pymavlink's bytes, and the session's unsigned setpoints and vision are those bytes."""

from __future__ import annotations

import fastcrc
import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from gateway.mavlink_session import GATEWAY_COMPID, GATEWAY_SYSID, MavlinkSession
from mhg_common.mavlink_fixed import decode_fixed, encode_fixed, fixed_layout
from mhg_common.mavlink_frames import split_frames


def _codec() -> mav.MAVLink:
    return mav.MAVLink(None, srcSystem=7, srcComponent=1)


def _as_reference(message: mav.MAVLink_message) -> dict[str, object]:
    return {name: getattr(message, name) for name in message.get_fieldnames()}


@pytest.mark.parametrize("version", [1, 2])
def test_random_attitude_and_landed_state_frames_decode_as_pymavlink_decodes_them(version: int) -> None:
    rng = np.random.default_rng(4)
    codec = _codec()
    reader = mav.MAVLink(None)
    attitude = fixed_layout(mav.MAVLink_attitude_quaternion_message)
    landed = fixed_layout(mav.MAVLink_extended_sys_state_message)
    for _ in range(200):
        q = rng.normal(size=4)
        # zeros at the end exercise MAVLink 2's trimmed payloads
        offset = [0.0, 0.0, 0.0, 0.0] if rng.random() < 0.5 else list(rng.normal(size=4))
        messages = [
            codec.attitude_quaternion_encode(int(rng.integers(0, 2**32)), *q, *rng.normal(size=3), offset),
            codec.extended_sys_state_encode(int(rng.integers(0, 5)), int(rng.integers(0, 5))),
        ]
        frames = [bytes(m.pack(codec, force_mavlink1=version == 1)) for m in messages]
        assert all(f[0] == (0xFE if version == 1 else 0xFD) for f in frames)
        for data, layout in zip(frames, (attitude, landed), strict=True):
            header = split_frames(data)
            assert header is not None
            ours = decode_fixed(data, header[0], layout)
            theirs = reader.decode(bytearray(data))
            assert ours is not None
            reference = _as_reference(theirs)
            for name, value in ours._asdict().items():
                expected = reference[name]
                assert (list(value) if isinstance(value, tuple) else value) == expected, name


@pytest.mark.parametrize("version", [1, 2])
def test_setpoints_and_vision_with_an_array_amid_the_wire_order_decode_as_pymavlink_decodes_them(
    version: int,
) -> None:
    """SET_ATTITUDE_TARGET's q and ODOMETRY's arrays sit elsewhere in the wire order than in the
    definition's (pymavlink's array_lengths follow the wire order): every field must still land.
    ODOMETRY's id needs MAVLink 2."""
    rng = np.random.default_rng(9)
    codec = _codec()
    reader = mav.MAVLink(None)
    setpoint = fixed_layout(mav.MAVLink_set_attitude_target_message)
    vision = fixed_layout(mav.MAVLink_odometry_message)
    for _ in range(100):
        messages = [
            codec.set_attitude_target_encode(
                int(rng.integers(0, 2**32)),
                1,
                1,
                int(rng.integers(0, 256)),
                list(rng.normal(size=4)),
                *rng.normal(size=4),
            ),
            codec.odometry_encode(
                int(rng.integers(0, 2**63)),
                1,
                12,
                *rng.normal(size=3),
                list(rng.normal(size=4)),
                *rng.normal(size=6),
                list(rng.normal(size=21)),
                list(rng.normal(size=21)),
                int(rng.integers(0, 256)),
                1,
                100,
            ),
        ]
        for message, layout in list(zip(messages, (setpoint, vision), strict=True))[: 2 if version == 2 else 1]:
            data = bytes(message.pack(codec, force_mavlink1=version == 1))
            header = split_frames(data)
            assert header is not None
            ours = decode_fixed(data, header[0], layout)
            assert ours is not None
            reference = _as_reference(reader.decode(bytearray(data)))
            for name, value in ours._asdict().items():
                expected = reference[name]
                got = list(value) if isinstance(value, tuple) else value
                assert got == (list(expected) if isinstance(expected, tuple) else expected), name


def test_a_flipped_bit_anywhere_but_the_marker_is_refused_by_the_crc() -> None:
    codec = _codec()
    data = bytes(codec.attitude_quaternion_encode(1234, 1.0, 0.0, 0.0, 0.0, 0.1, 0.2, 0.3, [0, 0, 0, 0]).pack(codec))
    layout = fixed_layout(mav.MAVLink_attitude_quaternion_message)
    header = split_frames(data)
    assert header is not None and decode_fixed(data, header[0], layout) is not None
    for i in range(10, len(data)):  # payload and CRC: the header's length byte would re-tile the frame
        corrupt = bytearray(data)
        corrupt[i] ^= 0x10
        assert decode_fixed(bytes(corrupt), header[0], layout) is None, i


def test_a_longer_payload_of_a_newer_dialect_reads_the_known_fields() -> None:
    codec = _codec()
    message = codec.extended_sys_state_encode(3, 2)
    layout = fixed_layout(mav.MAVLink_extended_sys_state_message)
    # The same message from a dialect with one more extension byte: length 3, CRC over it.
    payload = bytes([3, 2, 9])
    body = bytes([len(payload), 0, 0, 0, 7, 1]) + message.id.to_bytes(3, "little") + payload
    crc = fastcrc.crc16.mcrf4xx(body + bytes([layout.crc_extra]))
    data = bytes([0xFD]) + body + crc.to_bytes(2, "little")
    header = split_frames(data)
    assert header is not None
    decoded = decode_fixed(data, header[0], layout)
    assert decoded is not None and (decoded.vtol_state, decoded.landed_state) == (3, 2)


def test_a_message_with_text_is_left_to_pymavlink() -> None:
    with pytest.raises(ValueError, match="STATUSTEXT has a char field"):
        fixed_layout(mav.MAVLink_statustext_message)


def test_encoded_setpoints_and_vision_are_the_bytes_pymavlink_packs() -> None:
    rng = np.random.default_rng(11)
    ours, theirs = (
        mav.MAVLink(None, srcSystem=255, srcComponent=190),
        mav.MAVLink(None, srcSystem=255, srcComponent=190),
    )
    for i in range(300):
        ours.seq = theirs.seq = i % 256
        rates = [float(v) for v in rng.normal(size=3)] if i % 3 else [0.0, 0.0, 0.0]  # zeros: a trimmed payload
        thrust = float(rng.random()) if i % 5 else 0.0
        expected = theirs.set_attitude_target_encode(i, 3, 1, 128, [1.0, 0.0, 0.0, 0.0], *rates, thrust)
        frame = encode_fixed(mav.MAVLink_set_attitude_target_message, i, 1.0, 0.0, 0.0, 0.0, *rates, thrust, 3, 1, 128)
        assert frame.pack(ours) == bytes(expected.pack(theirs))
        p, q = [float(v) for v in rng.normal(size=3)], [float(v) for v in rng.normal(size=4)]
        covariance = [float("nan")] + [0.0] * 20
        expected = theirs.odometry_encode(
            10_000 * i, 20, 12, *p, q, *([float("nan")] * 6), covariance, covariance, 0, 6, 0
        )
        frame = encode_fixed(
            mav.MAVLink_odometry_message, 10_000 * i, *p, *q, *([float("nan")] * 6), *covariance, *covariance,
            20, 12, 0, 6, 0,
        )  # fmt: skip
        assert frame.pack(ours) == bytes(expected.pack(theirs))
    assert encode_fixed(mav.MAVLink_extended_sys_state_message, 0, 0).payload == b"\x00"  # one byte is kept


def test_a_signing_codec_refuses_a_fixed_frame() -> None:
    codec = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    codec.signing.sign_outgoing = True
    with pytest.raises(ValueError, match="unsigned"):
        encode_fixed(mav.MAVLink_extended_sys_state_message, 1, 2).pack(codec)


def test_an_unsigned_session_sends_the_setpoint_and_vision_pymavlink_would() -> None:
    session = MavlinkSession(3, 0.0)
    session.send_rates((0.1, -0.2, 0.3), 0.6, 1.25)
    session.send_vision(np.array([1.0, 2.0, -0.5]), np.array([1.0, 0.0, 0.0, 0.0]), 1.2)
    (sent,) = session.datagrams_to_send(1.25)  # the vision pose rides in the setpoint's datagram
    reference = mav.MAVLink(None, srcSystem=GATEWAY_SYSID, srcComponent=GATEWAY_COMPID)
    setpoint = reference.set_attitude_target_encode(1250, 3, 1, 128, [1.0, 0.0, 0.0, 0.0], 0.1, -0.2, 0.3, 0.6)
    head = bytes(setpoint.pack(reference))
    assert sent[: len(head)] == head
    reader = mav.MAVLink(None)
    messages = reader.parse_buffer(sent)
    assert [m.get_type() for m in messages] == ["SET_ATTITUDE_TARGET", "ODOMETRY"]
    vision = messages[1]
    assert (vision.time_usec, vision.x, vision.y, vision.z) == (1_200_000, 1.0, 2.0, -0.5)
    assert vision.get_seq() == 1
