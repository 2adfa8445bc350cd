"""Parameter protocol client (MAVLink PARAM_*): list, get, set, save to and load from a file.

Every PARAM_SET is answered by a PARAM_VALUE carrying the value the vehicle now holds; a
value that differs from the one sent is a rejection (the vehicle echoes the old value).
Names are at most 16 characters. Values are shown as floats; integer-typed parameters
(MAV_PARAM_TYPE_INT8..INT32) travel bytewise-encoded in the float field, as PX4 does: gs
learns each parameter's type from its PARAM_VALUE (reading it first if need be) and encodes
a PARAM_SET the same way. ArduPilot sends them C-cast (the number itself in the float): the
link's dialect sets `link.param_bytewise` (groundstation.dialects).
Meaning, unit and range come from the vehicle's component metadata (`metadata()`: the
parameter metadata JSON, PX4's schema, that COMPONENT_METADATA points to, read over MAVLink
FTP), as QGroundControl learns them; `set_` refuses a value outside the range it gives
before sending anything.
File format: QGroundControl's parameter file (`sysid compid NAME VALUE TYPE`, tab separated,
`#` comments); `NAME = VALUE` and `NAME VALUE` lines are accepted on load too.
"""

from __future__ import annotations

import math
import os
import struct
import time
from pathlib import Path

from groundstation.link import GsError, NoVehicle, Rejected, UsageError, VehicleLink
from quadsil import component_info

COMP_METADATA_TYPE_PARAMETER = 1

MAV_PARAM_TYPE_REAL32 = 9
PARAM_TIMEOUT_S = 1.0
PARAM_RETRIES = 3


def _name(msg) -> str:
    n = msg.param_id
    if isinstance(n, bytes):
        n = n.decode(errors="replace")
    return n.rstrip("\x00")


def check_name(name: str) -> str:
    if not name or len(name) > 16 or not name.isascii():
        raise UsageError(f"parameter name {name!r}: 1..16 ASCII characters")
    return name


_INT_FORMATS = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}


def _value(msg, link: VehicleLink | None = None) -> float:
    if link is not None:
        link.param_types[_name(msg)] = msg.param_type
    fmt = _INT_FORMATS.get(msg.param_type)
    if link is not None and not link.param_bytewise:
        fmt = None  # ArduPilot: C-cast, the value itself (groundstation.dialects)
    if fmt is not None and math.isfinite(msg.param_value):
        raw = struct.pack("<f", msg.param_value)
        return float(struct.unpack(fmt, raw[: struct.calcsize(fmt)])[0])
    return float(msg.param_value)


def encode(value: float, param_type: int) -> float:
    """The float to put in PARAM_SET.param_value for a parameter of this type."""
    fmt = _INT_FORMATS.get(param_type)
    if fmt is None:
        return float(value)
    if not math.isfinite(value) or value != int(value):
        raise UsageError(f"{value:g}: this parameter is an integer")
    try:
        raw = struct.pack(fmt, int(value)).ljust(4, b"\0")
    except struct.error:
        raise UsageError(f"{value:g} is out of range for this parameter's type") from None
    return struct.unpack("<f", raw)[0]


def _attempts(link: VehicleLink):
    """PARAM_RETRIES + 1 attempts, fewer if --timeout runs out first."""
    end = time.monotonic() + link.timeout_s
    for i in range(PARAM_RETRIES + 1):
        if i and time.monotonic() >= end:
            return
        yield i


def get(link: VehicleLink, name: str) -> float:
    name = check_name(name)
    for _ in _attempts(link):
        link.mav.param_request_read_send(
            link.target_system, link.target_component, name.encode(), -1
        )
        m = link.wait_for(lambda m: _name(m) == name, "PARAM_VALUE", PARAM_TIMEOUT_S)
        if m is not None:
            return _value(m, link)
    raise GsError(f"no PARAM_VALUE for {name} (unknown parameter, or no vehicle)")


def _mftp_path(uri: str) -> str:
    """'mftp://[;comp=N]etc/extras/x.json' -> 'etc/extras/x.json'; GsError for other schemes."""
    if not uri.startswith("mftp://"):
        raise GsError(f"metadata URI {uri!r}: only mftp:// (the vehicle's FTP) is fetched")
    rest = uri[len("mftp://") :]
    if rest.startswith(";comp="):
        rest = rest.split("/", 1)[1] if "/" in rest else ""
    return rest


def _fetch_json(link: VehicleLink, uri: str):
    from groundstation import ftp_client

    raw = ftp_client.read_file(link, _mftp_path(uri))
    if uri.endswith(".xz"):
        import lzma

        try:
            raw = lzma.decompress(raw)
        except lzma.LZMAError as e:
            raise GsError(f"{uri}: not xz ({e})") from None
    import json

    try:
        return json.loads(raw)
    except ValueError as e:
        raise GsError(f"{uri}: not JSON ({e})") from None


def metadata(link: VehicleLink) -> dict[str, dict]:
    """The vehicle's parameter metadata, name -> PX4 schema entry (shortDesc, units, min,
    max, default, values...): COMPONENT_METADATA (or COMPONENT_INFORMATION) gives the general
    metadata's URI, which lists the parameter metadata's. GsError when the vehicle has none."""
    msg = link.request_message(component_info.COMPONENT_METADATA, "COMPONENT_METADATA")
    uri = getattr(msg, "uri", "")
    if not uri:
        msg = link.request_message(component_info.COMPONENT_INFORMATION, "COMPONENT_INFORMATION")
        uri = getattr(msg, "general_metadata_uri", "")
    if not uri:
        raise GsError("the vehicle serves no component metadata")
    general = _fetch_json(link, uri)
    types = general.get("metadataTypes", []) if isinstance(general, dict) else []
    param_uri = next(
        (t.get("uri", "") for t in types if t.get("type") == COMP_METADATA_TYPE_PARAMETER), ""
    )
    if not param_uri:
        raise GsError("the vehicle's component metadata has no parameter metadata")
    crc = next((t.get("fileCrc") for t in types if t.get("uri") == param_uri), None)
    cached = _cache_path(param_uri, crc)
    doc = _read_cache(cached)
    if doc is None:
        doc = _fetch_json(link, param_uri)
        _write_cache(cached, doc)
    entries = doc.get("parameters", []) if isinstance(doc, dict) else []
    return {e["name"]: e for e in entries if isinstance(e, dict) and "name" in e}


# The parameter metadata is cached by its URI and CRC (as QGroundControl does): a PX4 serves
# ~60 kB of it, fetched once, not at every `gs param set`.
CACHE_DIR = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "quadsil-gs"


def _cache_path(uri: str, crc: object) -> Path | None:
    if not isinstance(crc, int) or crc == 0:
        return None  # no CRC to tell a changed file: fetch every time
    name = "".join(c if c.isalnum() else "_" for c in uri)[-80:]
    return CACHE_DIR / f"{name}-{crc:08x}.json"


def _read_cache(path: Path | None):
    if path is None:
        return None
    try:
        import json

        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _write_cache(path: Path | None, doc) -> None:
    if path is None:
        return
    try:
        import json

        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(doc))
        tmp.replace(path)
    except OSError:
        pass  # a read-only home: no cache, still correct


def metadata_or_none(link: VehicleLink) -> dict[str, dict] | None:
    """`metadata(link)`, or None when the vehicle serves none (ArduPilot, an old PX4): gs then
    shows bare names and leaves range checks to the vehicle."""
    try:
        return metadata(link)
    except GsError:
        return None


def describe(entry: dict | None) -> tuple[str, str, str]:
    """(unit, range, description) columns of `gs param list` from a metadata entry."""
    if not entry:
        return "", "", ""
    values = entry.get("values") or []
    if values:
        rng = ", ".join(f"{v.get('value')} {v.get('description', '')}".strip() for v in values)
    elif "min" in entry or "max" in entry:
        lo, hi = float(entry.get("min", -math.inf)), float(entry.get("max", math.inf))
        rng = f"[{lo:g}, {hi:g}]"
    else:
        rng = ""
    return str(entry.get("units", "")), rng, str(entry.get("shortDesc", ""))


def range_problem(entry: dict, value: float) -> str | None:
    """Why `value` is outside what the metadata allows (min, max, listed values), or None."""
    if math.isnan(value):
        return None  # not a range question: the vehicle refuses it, and says why
    lo, hi = entry.get("min"), entry.get("max")
    unit = f" {entry['units']}" if entry.get("units") else ""
    if isinstance(lo, int | float) and value < lo:
        return f"{value:g} is below the minimum {lo:g}{unit}"
    if isinstance(hi, int | float) and value > hi:
        return f"{value:g} is above the maximum {hi:g}{unit}"
    values = [v.get("value") for v in entry.get("values", []) if isinstance(v, dict)]
    if values and value not in values:
        labels = ", ".join(f"{v['value']} {v.get('description', '')}".strip()
                           for v in entry["values"])  # fmt: skip
        return f"{value:g} is not one of: {labels}"
    return None


def set_(link: VehicleLink, name: str, value: float, meta: dict[str, dict] | None = None) -> float:
    """PARAM_SET and wait for the echo; Rejected if the vehicle kept another value. With the
    vehicle's metadata (`meta`), a value outside its range is refused before sending."""
    name = check_name(name)
    entry = (meta or {}).get(name)
    if entry is not None:
        why = range_problem(entry, value)
        if why:
            raise UsageError(f"{name}: {why}; not sent")
    if name not in link.param_types:
        get(link, name)  # its type decides the encoding
    ptype = link.param_types[name]
    wire_value = encode(value, ptype) if link.param_bytewise else float(value)
    for _ in _attempts(link):
        link.mav.param_set_send(
            link.target_system, link.target_component, name.encode(), wire_value, ptype
        )
        m = link.wait_for(lambda m: _name(m) == name, "PARAM_VALUE", PARAM_TIMEOUT_S)
        if m is None:
            continue
        got = _value(m, link)
        if not _same(got, value):
            texts = [t for _, _, t in link.texts[-3:]]
            why = f" ({'; '.join(texts)})" if texts else ""
            raise Rejected(f"{name} = {value:g} rejected: vehicle keeps {got:g}{why}")
        return got
    raise NoVehicle(f"no PARAM_VALUE echo for {name} after {PARAM_RETRIES + 1} PARAM_SET")


def _same(a: float, b: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    # float32 on the wire
    return abs(a - b) <= 1e-6 * max(1.0, abs(b))


def list_all(link: VehicleLink, timeout_s: float | None = None) -> dict[str, float]:
    """PARAM_REQUEST_LIST; the missing indices are then asked for one by one."""
    total = timeout_s if timeout_s is not None else max(5.0, link.timeout_s)
    end = time.monotonic() + total
    got: dict[int, tuple[str, float]] = {}
    count: int | None = None
    link.mav.param_request_list_send(link.target_system, link.target_component)
    quiet_until = time.monotonic() + PARAM_TIMEOUT_S
    while time.monotonic() < end:
        m = link.recv("PARAM_VALUE", min(0.2, end - time.monotonic()))
        now = time.monotonic()
        if m is not None:
            count = m.param_count
            if 0 <= m.param_index < 65535:
                got[m.param_index] = (_name(m), _value(m, link))
            quiet_until = now + PARAM_TIMEOUT_S
            if len(got) >= count:
                break
            continue
        if now < quiet_until:
            continue
        if count is None:
            link.mav.param_request_list_send(link.target_system, link.target_component)
        else:
            for i in [i for i in range(count) if i not in got][:10]:
                link.mav.param_request_read_send(link.target_system, link.target_component, b"", i)
        quiet_until = now + PARAM_TIMEOUT_S
    if count is None:
        raise NoVehicle("no PARAM_VALUE answered PARAM_REQUEST_LIST")
    if len(got) < count:
        raise GsError(f"parameter list incomplete: {len(got)} of {count} within {total:g} s")
    return {name: v for _, (name, v) in sorted(got.items())}


def save(
    params: dict[str, float],
    path: Path,
    sysid: int = 1,
    compid: int = 1,
    types: dict[str, int] | None = None,
) -> None:
    lines = [
        "# quadsil gs parameter file (QGroundControl format)",
        "# sysid compid name value type",
    ]
    for name, v in sorted(params.items()):
        t = (types or {}).get(name, MAV_PARAM_TYPE_REAL32)
        lines.append(f"{sysid}\t{compid}\t{name}\t{v:.9g}\t{t}")
    path.write_text("\n".join(lines) + "\n")


def parse_file(path: Path) -> dict[str, float]:
    """QGC lines, `NAME = VALUE` or `NAME VALUE`; errors name the file and line."""
    try:
        text = path.read_text()
    except OSError as e:
        raise UsageError(f"{path}: {e.strerror}") from None
    out: dict[str, float] = {}
    for i, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.replace("=", " ").split()
        if len(parts) >= 4:
            name, val = parts[2], parts[3]
        elif len(parts) == 2:
            name, val = parts
        else:
            raise UsageError(f"{path}:{i}: expected 'NAME VALUE' or a QGC parameter line")
        try:
            v = float(val)
        except ValueError:
            raise UsageError(f"{path}:{i}: {name}: {val!r} is not a number") from None
        out[check_name(name)] = v
    return out


def load(link: VehicleLink, path: Path) -> dict[str, float]:
    values = parse_file(path)
    return {name: set_(link, name, v) for name, v in values.items()}
