"""Fast MAVLink 2 framing for the messages of the plant link, used by both of its ends.

In lockstep every exchange step moves four frames one way and one the other, strictly in
series, so per-frame cost is simulation speed. pymavlink packs a frame in ~4 us and parses one
in ~7 us through its generic machinery (a message object, a header object, a byte-at-a-time
parser state machine); a precompiled `struct` and one CRC call do the same in ~1-2 us.

This is not a second MAVLink implementation: the layout of each message (field order, array
lengths, CRC extra) is read from pymavlink's own generated class, so the two cannot disagree,
and tests/unit/test_hilcodec.py checks the bytes against pymavlink's for every message here.
Only unsigned MAVLink 2 frames take this path: a signed frame, a MAVLink 1 frame, an unknown
message id or anything malformed is left to pymavlink (which counts it), so the fast path
changes speed, never behaviour.

Frame: 0xFD, len, incompat_flags, compat_flags, seq, sysid, compid, msgid (3 bytes LE),
payload (trailing zero bytes stripped, at least one byte kept), CRC-16/MCRF4XX over
len..payload plus the message's CRC extra byte (little endian).
"""

from __future__ import annotations

import operator
import os
import struct
from collections.abc import Sequence
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from fastcrc.crc16 import mcrf4xx  # pymavlink's own dependency, for the same CRC
from pymavlink.dialects.v20 import common as mavlink

_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
HEADER_LEN = 10
STX_V2 = 0xFD
STX_V1 = 0xFE
IFLAG_SIGNED = 0x01
SIGNATURE_LEN = 13


class MessageCodec:
    """Pack and unpack one message type: wire-order values <-> frame bytes."""

    __slots__ = ("_fields", "_id3", "_id_hi", "_id_lo", "_pick", "cls", "crc_extra", "light",
                 "msgid", "name", "payload", "size")  # fmt: skip

    def __init__(self, cls: type) -> None:
        self.cls = cls
        self.msgid: int = cls.id
        self.name: str = cls.msgname
        self.crc_extra = bytes([cls.crc_extra])
        self.payload: struct.Struct = cls.unpacker
        self.size = self.payload.size
        self._id_lo, self._id_hi = self.msgid & 0xFFFF, self.msgid >> 16
        self._id3 = self.msgid.to_bytes(3, "little")  # the header's msgid bytes
        # Where each constructor argument sits in the flat wire-order tuple (pymavlink's
        # `orders`/`lengths`, as its decode() uses them): (start, length), length 0 = scalar.
        starts = [sum(cls.lengths[:k]) for k in range(len(cls.lengths))]
        self._fields = tuple(
            (starts[o], 0 if cls.lengths[o] == 1 else cls.lengths[o]) for o in cls.orders
        )
        self.light = _light_class(cls)
        # No arrays: one C-level reorder (identity for most messages) instead of a loop.
        scalar = all(n == 0 for _, n in self._fields)
        self._pick = operator.itemgetter(*(s for s, _ in self._fields)) if scalar else None

    def pack(self, seq: int, sysid: int, compid: int, *wire_values: Any) -> bytes:
        """One unsigned MAVLink 2 frame; `wire_values` flat, in the wire (size-sorted) order."""
        body = self.payload.pack(*wire_values).rstrip(b"\0") or b"\0"
        head = _HEADER.pack(STX_V2, len(body), 0, 0, seq, sysid, compid, self._id_lo, self._id_hi)
        crc = mcrf4xx(head[1:] + body + self.crc_extra, 0xFFFF)
        return head + body + _CRC.pack(crc)

    def unpack(self, frame: bytes) -> tuple | None:
        """The flat wire-order values of a whole unsigned MAVLink 2 frame of this message, or
        None if it is not one (signed, other id, wrong length, bad CRC): then pymavlink decides."""
        n = len(frame)
        if n < HEADER_LEN + 3 or frame[0] != STX_V2 or frame[2] != 0:
            return None
        mlen = frame[1]
        if n != HEADER_LEN + mlen + 2 or mlen > self.size:
            return None
        if frame[7:10] != self._id3:
            return None
        end = HEADER_LEN + mlen
        if mcrf4xx(frame[1:end] + self.crc_extra, 0xFFFF) != frame[end] | frame[end + 1] << 8:
            return None
        if mlen == self.size:  # untruncated: straight from the frame, no copy
            return self.payload.unpack_from(frame, HEADER_LEN)
        # MAVLink 2 payload truncation: zeros restored
        return self.payload.unpack(frame[HEADER_LEN:end] + bytes(self.size - mlen))

    def fields_from_wire(self, wire_values: Sequence[Any]) -> list[Any]:
        """Flat wire-order values -> the message class's constructor arguments."""
        t = tuple(wire_values)
        if self._pick is not None:
            return list(self._pick(t))
        return [t[s] if n == 0 else list(t[s : s + n]) for s, n in self._fields]

    def message(self, frame: bytes) -> Any | None:
        """`unpack` as a message object with pymavlink's field names and accessors
        (`get_type`, `get_msgId`, `get_srcSystem`, `get_srcComponent`, `get_seq`, `to_dict`),
        or None where `unpack` is None. A light object, not pymavlink's: building that costs
        more than the whole decode here."""
        t = self.unpack(frame)
        if t is None:
            return None
        m = self.light(*(self._pick(t) if self._pick is not None else self.fields_from_wire(t)))
        m._src = (frame[5], frame[6], frame[4])
        return m


class LightMessage:
    """Base of the light message classes: pymavlink's read accessors over slots."""

    __slots__ = ("_quadsil_addr", "_src")
    _type = ""
    _msgid = -1
    _fieldnames: tuple[str, ...] = ()

    def get_type(self) -> str:
        return self._type

    def get_msgId(self) -> int:
        return self._msgid

    def get_srcSystem(self) -> int:
        return self._src[0]

    def get_srcComponent(self) -> int:
        return self._src[1]

    def get_seq(self) -> int:
        return self._src[2]

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"mavpackettype": self._type}
        for name in self._fieldnames:
            d[name] = getattr(self, name)
        return d

    def __repr__(self) -> str:
        return f"{self._type} {self.to_dict()}"


def _light_class(cls: type) -> type:
    """A slotted class with `cls`'s fields as positional __init__ arguments. The __init__ is
    generated (as collections.namedtuple does) because a setattr loop costs twice as much."""
    names = tuple(cls.fieldnames)
    args = ", ".join(names)
    body = "".join(f"    self.{n} = {n}\n" for n in names) or "    pass\n"
    ns: dict[str, Any] = {}
    exec(f"def __init__(self, {args}):\n{body}", ns)
    return type(
        f"Light_{cls.msgname}",
        (LightMessage,),
        {"__slots__": names, "__init__": ns["__init__"], "_type": cls.msgname,
         "_msgid": cls.id, "_fieldnames": names},
    )  # fmt: skip


HIL_SENSOR = MessageCodec(mavlink.MAVLink_hil_sensor_message)
HIL_GPS = MessageCodec(mavlink.MAVLink_hil_gps_message)
HIL_STATE_QUATERNION = MessageCodec(mavlink.MAVLink_hil_state_quaternion_message)
ODOMETRY = MessageCodec(mavlink.MAVLink_odometry_message)
HIL_ACTUATOR_CONTROLS = MessageCodec(mavlink.MAVLink_hil_actuator_controls_message)
BY_ID: dict[int, MessageCodec] = {
    c.msgid: c for c in (HIL_SENSOR, HIL_GPS, HIL_STATE_QUATERNION, ODOMETRY, HIL_ACTUATOR_CONTROLS)
}


def split_frames(data: bytes) -> list[tuple[int, bytes]] | None:
    """A datagram as whole MAVLink frames [(msgid, frame bytes)], or None if it is not a
    sequence of whole frames (then only the full parser can say what it is)."""
    out = []
    i, n = 0, len(data)
    while i < n:
        magic = data[i]
        if magic == STX_V2 and i + HEADER_LEN <= n:  # 10-byte header, 2 CRC, 13 signature
            size = 12 + data[i + 1] + (SIGNATURE_LEN if data[i + 2] & IFLAG_SIGNED else 0)
            msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
        elif magic == STX_V1 and i + 6 <= n:
            size = 8 + data[i + 1]
            msgid = data[i + 5]
        else:
            return None
        if i + size > n:
            return None
        out.append((msgid, data[i : i + size]))
        i += size
    return out


def decode_fast(
    frames: Sequence[tuple[int, bytes]], codecs: dict[int, MessageCodec]
) -> list | None:
    """pymavlink messages for frames that all take the fast path, else None (the caller then
    hands the whole datagram to pymavlink, which decodes or counts every frame itself)."""
    out = []
    for msgid, frame in frames:
        codec = codecs.get(msgid)
        m = codec.message(frame) if codec is not None else None
        if m is None:
            return None
        out.append(m)
    return out
