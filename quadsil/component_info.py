"""COMPONENT_INFORMATION (395) and COMPONENT_METADATA (397), which pymavlink's common dialect
lacks, as pymavlink message classes registered in that dialect, so both ends of a link (the
autopilot answering MAV_CMD_REQUEST_MESSAGE, a ground station asking) send and decode them
like any other message.

Fields as in MAVLink's common.xml: a URI (mftp://... on the vehicle's FTP server) of the
"general" component metadata JSON and its CRC32 (MAVLink's: crc32part, from 0). Wire order and
CRC extra are derived here the way mavgen derives them (fields sorted by type size; CRC-16
over the message and field names), not typed in.
"""

from __future__ import annotations

import os
import struct

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.generator.mavcrc import x25crc

COMPONENT_INFORMATION = 395
COMPONENT_METADATA = 397
URI_LEN = 100

_SIZES = {"uint32_t": 4, "char": 1}
_CODES = {"uint32_t": "I", "char": "s"}


def _crc_extra(name: str, ordered: list[tuple[str, str, int]]) -> int:
    crc = x25crc()
    crc.accumulate_str(name + " ")
    for ftype, fname, n in ordered:
        crc.accumulate_str(ftype + " ")
        crc.accumulate_str(fname + " ")
        if n:
            crc.accumulate([n])
    return (crc.crc & 0xFF) ^ (crc.crc >> 8)


def _message_class(msgid: int, msgname: str, fields: list[tuple[str, str, int]]) -> type:
    """A class like pymavlink's generated ones; fields: (type, name, array length or 0)."""
    ordered = sorted(fields, key=lambda f: -_SIZES[f[0]])  # stable, as mavgen
    names = [f[1] for f in fields]
    ordered_names = [f[1] for f in ordered]
    fmt = "<" + "".join(f"{n}s" if t == "char" else _CODES[t] for t, _, n in ordered)
    # (assigned to the class below under pymavlink's names: a class body reads these only if
    # their names differ from its own)
    types_ = [f[0] for f in fields]
    orders_ = [ordered_names.index(n) for n in names]
    lengths_ = [1] * len(fields)
    array_lengths_ = [f[2] for f in ordered]
    no_meta: dict[str, str] = {}

    class Msg(mavlink2.MAVLink_message):
        id = msgid
        fieldnames = names
        ordered_fieldnames = ordered_names
        fieldtypes = types_
        orders = orders_
        lengths = lengths_
        array_lengths = array_lengths_
        fielddisplays_by_name = fieldenums_by_name = fieldunits_by_name = no_meta
        crc_extra = _crc_extra(msgname, ordered)
        unpacker = struct.Struct(fmt)
        instance_field = None
        instance_offset = -1

        def __init__(self, *values) -> None:
            mavlink2.MAVLink_message.__init__(self, msgid, msgname)
            self._fieldnames = names
            self._instance_field = None
            self._instance_offset = -1
            for (ftype, fname, _), v in zip(fields, values, strict=True):
                if ftype == "char":
                    raw = v.encode() if isinstance(v, str) else bytes(v)
                    setattr(self, "_" + fname + "_raw", raw)
                    v = raw.split(b"\0", 1)[0].decode("ascii", errors="replace")
                setattr(self, fname, v)

        def pack(self, mav, force_mavlink1: bool = False) -> bytes:
            vals = [
                getattr(self, "_" + n + "_raw") if t == "char" else getattr(self, n)
                for t, n, _ in ordered
            ]
            return self._pack(mav, self.crc_extra, self.unpacker.pack(*vals), force_mavlink1)

    Msg.msgname = msgname
    Msg.__name__ = Msg.__qualname__ = f"MAVLink_{msgname.lower()}_message"
    return Msg


ComponentInformation = _message_class(
    COMPONENT_INFORMATION,
    "COMPONENT_INFORMATION",
    [
        ("uint32_t", "time_boot_ms", 0),
        ("uint32_t", "general_metadata_file_crc", 0),
        ("char", "general_metadata_uri", URI_LEN),
        ("uint32_t", "peripherals_metadata_file_crc", 0),
        ("char", "peripherals_metadata_uri", URI_LEN),
    ],
)
ComponentMetadata = _message_class(
    COMPONENT_METADATA,
    "COMPONENT_METADATA",
    [("uint32_t", "time_boot_ms", 0), ("uint32_t", "file_crc", 0), ("char", "uri", URI_LEN)],
)

for _cls in (ComponentInformation, ComponentMetadata):
    mavlink2.mavlink_map.setdefault(_cls.id, _cls)
