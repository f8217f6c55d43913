"""Decode one MAVLink frame of a fixed numeric layout without pymavlink's stream parser, and
encode one without pymavlink's message objects. Pure.

Why: pymavlink's ``parse_buffer`` walks each frame byte by byte through its stream parser and
builds a message object, several times the work of what a frame needs. A fleet's gateway decodes
every vehicle's ATTITUDE_QUATERNION, 50 a second each, so that parser grows into a large share of
the gateway at a fleet. A frame already split by its header (mhg_common.mavlink_frames) needs only
its CRC checked and its payload unpacked.

Nothing here is hand-written MAVLink: the layout (the payload's ``struct`` format in wire order,
the field names, array lengths) and the CRC_EXTRA seed are pymavlink's own class attributes for
the message, and the CRC is X.25 (CRC-16/MCRF4XX), computed by fastcrc as pymavlink does. A
MAVLink 2 payload whose trailing zeros the sender trimmed is zero-extended first, as the spec says.
Only messages with numeric fields take this path (no char arrays, which pymavlink decodes as text).

Encoding (``encode_fixed``) is the same in reverse for the frames a fleet's gateway sends most:
every vehicle's SET_ATTITUDE_TARGET twice a tick and its ODOMETRY 30 times a second. pymavlink
builds a message object, then a header object, and checksums in Python: about 15 µs a frame on this
host, against a few for the payload's ``struct`` and one fastcrc call. Unsigned frames only:
a session with a signing key signs through pymavlink.
"""

from __future__ import annotations

import collections
import struct
from typing import Any, NamedTuple

import fastcrc

from mhg_common.mavlink_frames import FrameHeader

_STX_V2 = 0xFD
_V2_HEADER = 10
_V1_HEADER = 6


class FixedLayout(NamedTuple):
    """What decoding one message needs, taken from its pymavlink class."""

    msgid: int
    name: str
    """pymavlink's message name (ATTITUDE_QUATERNION)."""
    crc_extra: int
    unpacker: Any  # struct.Struct of the payload in wire order
    picks: tuple[int | slice, ...]
    """Where each field of the definition's order lies among the unpacked values (arrays: slices)."""
    message: Any
    """A named tuple of the fields in the message definition's order (arrays as tuples)."""


def fixed_layout(message_class: Any) -> FixedLayout:
    """The layout of a pymavlink message class; ValueError if it has a char field."""
    if any(t == "char" for t in message_class.fieldtypes):
        raise ValueError(f"{message_class.msgname} has a char field: decode it with pymavlink")
    lengths = dict(zip(message_class.ordered_fieldnames, message_class.array_lengths, strict=True))  # wire order
    at: dict[str, int | slice] = {}
    i = 0
    for name in message_class.ordered_fieldnames:  # wire order
        count = lengths[name]
        at[name] = slice(i, i + count) if count else i
        i += count or 1
    return FixedLayout(
        message_class.id,
        message_class.msgname,
        message_class.crc_extra,
        message_class.unpacker,
        tuple(at[name] for name in message_class.fieldnames),
        collections.namedtuple(message_class.msgname.title().replace("_", ""), message_class.fieldnames),
    )


def decode_fixed(data: bytes, frame: FrameHeader, layout: FixedLayout) -> Any | None:
    """Frame ``frame`` of ``data`` (of message ``layout.msgid``) as ``layout.message``; None when
    its CRC is wrong (corrupt, or another dialect's message of that id)."""
    header = _V2_HEADER if data[frame.start] == _STX_V2 else _V1_HEADER
    length = data[frame.start + 1]
    crc_at = frame.start + header + length
    crc = fastcrc.crc16.mcrf4xx(data[frame.start + 1 : crc_at] + bytes((layout.crc_extra,)))
    if crc != data[crc_at] | data[crc_at + 1] << 8:
        return None
    payload = data[frame.start + header : crc_at]
    size = layout.unpacker.size
    if length < size:
        payload += bytes(size - length)
    elif length > size:
        payload = payload[:size]  # a newer dialect's extensions this one does not know
    values = layout.unpacker.unpack(payload)
    return layout.message._make([values[at] for at in layout.picks])


_V2_HEADER_LAYOUT = struct.Struct("<BBBBBBBHB")  # STX, length, flags (2), seq, sysid, compid, msgid (24 bits)


class FixedFrame(NamedTuple):
    """A message encoded but not framed yet: a session queues it, and its sequence number and
    sender are taken from the session's pymavlink codec when it leaves (``pack``), as for
    pymavlink's own messages."""

    msgid: int
    crc_extra: int
    payload: bytes
    """Trailing zero bytes trimmed (MAVLink 2), at least one byte left, as pymavlink sends it."""

    def get_msgId(self) -> int:
        """The message id, by pymavlink's accessor's name: the session treats both kinds alike."""
        return self.msgid

    def pack(self, codec: Any) -> bytes:
        """The MAVLink 2 frame from ``codec``'s sequence number and system and component ids
        (ValueError if the codec signs: a signed frame is pymavlink's to build)."""
        if codec.signing.sign_outgoing:
            raise ValueError("a fixed frame is unsigned: encode a signed session's frames with pymavlink")
        msgid, length = self.msgid, len(self.payload)
        sender = codec.seq, codec.srcSystem, codec.srcComponent
        header = _V2_HEADER_LAYOUT.pack(_STX_V2, length, 0, 0, *sender, msgid & 0xFFFF, msgid >> 16)
        body = header + self.payload
        crc = fastcrc.crc16.mcrf4xx(body[1:] + bytes((self.crc_extra,)))
        return body + crc.to_bytes(2, "little")


def encode_fixed(message_class: Any, *wire_values: float) -> FixedFrame:
    """Message ``message_class`` (pymavlink's class) from its fields' values in wire order, arrays
    flattened (the order of the class's ``unpacker``, which says it: SET_ATTITUDE_TARGET is
    time_boot_ms, q[4], the three rates, thrust, then the target and type mask)."""
    payload = message_class.unpacker.pack(*wire_values).rstrip(b"\0") or b"\0"
    return FixedFrame(message_class.id, message_class.crc_extra, payload)
