"""A streaming ULog writer (PX4's log format, .ulg: docs.px4.io "ULog File Format", version 1).

Why not a library: pyulog (the reference reader, used by the tests) writes ULog only from a
whole in-memory `ULog` object at once (`ULog.create(...)`, `write_ulog`). An onboard log is
appended as the flight goes: the file can be listed and downloaded while flying, a crash keeps
everything written so far, memory stays bounded. So the writer is here; it only appends (no
header field is rewritten later), so any prefix of a log is a valid log, which is what makes an
interrupted download resumable and never corrupt.

Contract: `ULogWriter(start_us)` builds byte strings (no I/O): `header()` first, then
definitions (`info`, `param`, `format`), then in the data section `subscribe` (one msg_id per
topic), `data` and `text`. Topics are declared as (type, name) fields with a uint64
`timestamp` first (microseconds, the autopilot clock), arrays as "float[3]".
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

MAGIC = b"ULog\x01\x12\x35"
VERSION = 1
_MSG = struct.Struct("<HB")  # msg_size (payload only), msg_type

TYPES = {
    "int8_t": "b",
    "uint8_t": "B",
    "int16_t": "h",
    "uint16_t": "H",
    "int32_t": "i",
    "uint32_t": "I",
    "int64_t": "q",
    "uint64_t": "Q",
    "float": "f",
    "double": "d",
    "bool": "?",
    "char": "c",
}

# Logging levels of 'L' messages (ASCII digits, as syslog): '3' error ... '6' info.
LOG_ERR, LOG_WARNING, LOG_NOTICE, LOG_INFO = b"3", b"4", b"5", b"6"


def _message(kind: bytes, payload: bytes) -> bytes:
    if len(payload) > 0xFFFF:
        raise ValueError(f"ULog message of {len(payload)} bytes > 65535")
    return _MSG.pack(len(payload), kind[0]) + payload


def _split(ftype: str) -> tuple[str, int]:
    """'float[3]' -> ('float', 3); 'float' -> ('float', 0)."""
    if ftype.endswith("]"):
        base, n = ftype[:-1].split("[")
        return base, int(n)
    return ftype, 0


@dataclass(frozen=True)
class Topic:
    """A declared message format: its name, fields, and the struct that packs one sample."""

    name: str
    fields: tuple[tuple[str, str], ...]
    packer: struct.Struct
    msg_id: int

    def pack(self, values: tuple) -> bytes:
        return self.packer.pack(*values)


class ULogWriter:
    """Bytes of one ULog file, in order. Not thread-bound: the caller moves them to disk."""

    def __init__(self, start_us: int) -> None:
        self.start_us = int(start_us)
        self.topics: dict[str, Topic] = {}

    def header(self) -> bytes:
        """File header and the flag-bits message (which must follow it): no compat or
        incompat flags, no appended data."""
        flags = bytes(8) + bytes(8) + struct.pack("<3Q", 0, 0, 0)
        return MAGIC + bytes([VERSION]) + struct.pack("<Q", self.start_us) + _message(b"B", flags)

    @staticmethod
    def _key_value(ftype: str, key: str, value: object) -> bytes:
        base, n = _split(ftype)
        if base == "char":
            raw = str(value).encode()
            k = f"char[{len(raw)}] {key}".encode()
        else:
            raw = struct.pack("<" + TYPES[base] * max(n, 1), *(value if n else (value,)))
            k = f"{ftype} {key}".encode()
        return bytes([len(k)]) + k + raw

    def info(self, key: str, value: object, ftype: str = "char") -> bytes:
        """An 'I' message: e.g. info("sys_name", "quadsil"), info("time_ref_utc", 0, "int32_t")."""
        return _message(b"I", self._key_value(ftype, key, value))

    def param(self, name: str, value: float, is_float: bool) -> bytes:
        """A 'P' message: float or int32_t, as PX4 logs its parameters."""
        ftype = "float" if is_float else "int32_t"
        return _message(b"P", self._key_value(ftype, name, value if is_float else int(value)))

    def format(self, name: str, fields: list[tuple[str, str]]) -> Topic:
        """Declare a topic; returns it (with its msg_id) and keeps the 'F' message to write
        via `definition(topic)`. fields: (type, name), timestamp first."""
        if not fields or fields[0] != ("uint64_t", "timestamp"):
            raise ValueError(f"{name}: the first field must be uint64_t timestamp")
        codes = "".join(TYPES[_split(t)[0]] * max(_split(t)[1], 1) for t, _ in fields)
        topic = Topic(name, tuple(fields), struct.Struct("<" + codes), len(self.topics))
        self.topics[name] = topic
        return topic

    @staticmethod
    def definition(topic: Topic) -> bytes:
        text = topic.name + ":" + "".join(f"{t} {n};" for t, n in topic.fields)
        return _message(b"F", text.encode())

    @staticmethod
    def subscribe(topic: Topic, multi_id: int = 0) -> bytes:
        """The 'A' message that starts a topic's data (data section)."""
        return _message(b"A", struct.pack("<BH", multi_id, topic.msg_id) + topic.name.encode())

    @staticmethod
    def data(topic: Topic, values: tuple) -> bytes:
        """One 'D' sample; values flat, in field order (arrays spread), timestamp first."""
        return _message(b"D", struct.pack("<H", topic.msg_id) + topic.packer.pack(*values))

    @staticmethod
    def text(level: bytes, timestamp_us: int, message: str) -> bytes:
        """An 'L' logged string (what PX4 logs of its console/STATUSTEXT)."""
        return _message(b"L", level + struct.pack("<Q", int(timestamp_us)) + message.encode())
