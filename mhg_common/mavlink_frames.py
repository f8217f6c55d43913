"""Split a UDP datagram into MAVLink frames by their headers alone, before any decoding. Pure.

Why: pymavlink's robust parser walks a garbage datagram byte by byte looking for a start marker,
and decodes every frame it finds, whoever sent it. A flood of random bytes or of other systems'
frames then costs the receiving event loop far more than the traffic it serves. MAVLink over UDP
(PX4, ArduPilot, MAVSDK, MAVProxy) puts whole frames in each datagram, so a datagram whose
headers do not tile it exactly is refused whole, and only frames from the wanted system are
handed to the decoder: the cost of hostile traffic is one header walk per datagram.

Layout (MAVLink spec, "Packet Serialization"):
  v2: 0xFD, len, incompat_flags, compat_flags, seq, sysid, compid, msgid (3 bytes LE), payload,
      CRC (2), and a 13-byte signature when incompat_flags & 0x01;
  v1: 0xFE, len, seq, sysid, compid, msgid (1 byte), payload, CRC (2).
"""

from __future__ import annotations

from typing import NamedTuple

_STX_V2 = 0xFD
_STX_V1 = 0xFE
_V2_HEADER = 10
_V1_HEADER = 6
_CRC = 2
_SIGNATURE = 13
_IFLAG_SIGNED = 0x01
_KNOWN_IFLAGS = _IFLAG_SIGNED


class FrameHeader(NamedTuple):
    """Where one frame lies in its datagram and who sent what."""

    start: int
    end: int
    sysid: int
    compid: int
    msgid: int
    seq: int
    """The sender's sequence number (one counter per sender and link, mod 256)."""


def split_frames(data: bytes) -> list[FrameHeader] | None:
    """The frames that tile ``data`` exactly, in order; None if the bytes are not whole MAVLink
    frames (a bad start marker, an unknown incompat flag, a length running past the end)."""
    frames: list[FrameHeader] = []
    i, n = 0, len(data)
    while i < n:
        stx = data[i]
        if stx == _STX_V2:
            if i + _V2_HEADER > n or data[i + 2] & ~_KNOWN_IFLAGS:
                return None
            end = i + _V2_HEADER + data[i + 1] + _CRC + (_SIGNATURE if data[i + 2] & _IFLAG_SIGNED else 0)
            msgid = int.from_bytes(data[i + 7 : i + 10], "little")
            header = FrameHeader(i, end, data[i + 5], data[i + 6], msgid, data[i + 4])
        elif stx == _STX_V1:
            if i + _V1_HEADER > n:
                return None
            end = i + _V1_HEADER + data[i + 1] + _CRC
            header = FrameHeader(i, end, data[i + 3], data[i + 4], data[i + 5], data[i + 2])
        else:
            return None
        if end > n:
            return None
        frames.append(header)
        i = end
    return frames or None
