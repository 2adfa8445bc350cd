"""ArduPilot's packed parameter file, `@PARAM/param.pck`, served over MAVLink FTP so that
MAVProxy (and any client of that format) gets every parameter in one download instead of
waiting for the PARAM_VALUE stream (issue 20: `param set` within 2 s of "Detected vehicle").

Contract: `pack(entries, with_defaults, start, count) -> bytes`, a pure function of the
values; `build(store, query)` answers a `param.pck?...` query for a ParamStore. The format (as
ArduPilot's libraries/AP_Filesystem/README.md describes it, and MAVProxy's
lib/param_ftp.py reads it), little-endian:

- header: magic u16 (0x671b; 0x671c when defaults follow values), num_params u16 (in this
  file), total_params u16 (of the vehicle);
- per parameter: a type byte (low nibble: 1 int8, 2 int16, 3 int32, 4 float; high nibble
  flags, bit 0 = a default value follows), a length byte (low nibble: how many leading name
  bytes are the previous name's, 0..15; high nibble: the remaining name length - 1), the
  remaining name bytes, the value, and the default when flagged (only where it differs from
  the value, as ArduPilot).

ArduPilot pads entries with zero bytes so that a value never straddles an FTP block (a
re-fetched block of a file that changed could splice two versions of one value); our FTP
server reads a snapshot taken at OpenFileRO, so every block comes from the same file and no
padding is needed (readers skip padding anyway).

Query keys (ArduPilot's): `withdefaults=1`, `start=N`, `count=N`; anything else is refused
(ValueError), so the server NAKs it rather than serve something the client did not ask for.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

MAGIC = 0x671B
MAGIC_WITH_DEFAULTS = 0x671C
TYPE_INT32, TYPE_FLOAT = 3, 4
FLAG_DEFAULT = 0x10  # flags (high nibble) bit 0
PATH = "@PARAM/param.pck"
QUERY_KEYS = frozenset({"withdefaults", "start", "count"})


@dataclass(frozen=True)
class Entry:
    """One parameter: name (ASCII, 1..16 chars), float or int32, value and default."""

    name: str
    is_float: bool
    value: float
    default: float


def pack(
    entries: Sequence[Entry], with_defaults: bool = False, start: int = 0, count: int | None = None
) -> bytes:
    chosen = list(entries[start : None if count is None else start + count])
    magic = MAGIC_WITH_DEFAULTS if with_defaults else MAGIC
    out = bytearray(struct.pack("<HHH", magic, len(chosen), len(entries)))
    last = b""
    for e in chosen:
        name = e.name.encode("ascii")
        if not 1 <= len(name) <= 16:
            raise ValueError(f"parameter name {e.name!r}: 1..16 characters")
        common = 0
        while common < min(15, len(name) - 1, len(last)) and name[common] == last[common]:
            common += 1
        fmt, ptype = ("<f", TYPE_FLOAT) if e.is_float else ("<i", TYPE_INT32)
        value = struct.pack(fmt, e.value if e.is_float else int(e.value))
        default = struct.pack(fmt, e.default if e.is_float else int(e.default))
        flagged = with_defaults and default != value
        out += bytes(
            [ptype | (FLAG_DEFAULT if flagged else 0), ((len(name) - common - 1) << 4) | common]
        )
        out += name[common:] + value + (default if flagged else b"")
        last = name
    return bytes(out)


def parse_query(query: str) -> dict[str, int]:
    """'withdefaults=1&start=5' -> {'withdefaults': 1, 'start': 5}; ValueError on an unknown
    key or a value that is not a non-negative integer."""
    out: dict[str, int] = {}
    for item in filter(None, query.split("&")):
        key, _, text = item.partition("=")
        if key not in QUERY_KEYS or not text.isdigit():
            raise ValueError(f"param.pck query {item!r}")
        out[key] = int(text)
    return out


def build(store: Any, query: str = "") -> bytes:
    """The file for a ParamStore (autopilot.mavlink.params_server) and a query string."""
    q = parse_query(query)
    entries = [Entry(d.name, d.kind == "float", store.get(d.name), d.default) for d in store.table]
    return pack(entries, bool(q.get("withdefaults", 0)), q.get("start", 0), q.get("count"))
