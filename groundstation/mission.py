"""Mission protocol client (MAVLink mission microservice): upload, download, clear, start.

Upload: MISSION_COUNT -> the vehicle asks each item with MISSION_REQUEST_INT (or the legacy
MISSION_REQUEST) -> MISSION_ITEM_INT -> MISSION_ACK. Download: MISSION_REQUEST_LIST ->
MISSION_COUNT -> MISSION_REQUEST_INT per item -> MISSION_ITEM_INT -> our MISSION_ACK.
Timeouts and re-sends per the protocol: when the vehicle goes quiet we repeat our last message.

Waypoint files: one waypoint a line, `north east up [yaw_deg]` in metres from home (Z up,
commas or spaces, `#` comments); or QGroundControl's `QGC WPL 110` text format, as written by
`gs mission download`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

from groundstation.link import GsError, NoVehicle, Rejected, UsageError, VehicleLink
from quadsil.frames import GeoOrigin

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_FRAME_GLOBAL = 0
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_MISSION_TYPE_MISSION = 0
MAV_MISSION_ACCEPTED = 0
MAV_MISSION_RESULT = {
    0: "ACCEPTED",
    1: "ERROR",
    2: "UNSUPPORTED_FRAME",
    3: "UNSUPPORTED",
    4: "NO_SPACE",
    5: "INVALID",
    6: "INVALID_PARAM1",
    7: "INVALID_PARAM2",
    8: "INVALID_PARAM3",
    9: "INVALID_PARAM4",
    10: "INVALID_PARAM5_X",
    11: "INVALID_PARAM6_Y",
    12: "INVALID_PARAM7",
    13: "INVALID_SEQUENCE",
    14: "DENIED",
    15: "OPERATION_CANCELLED",
}

ITEM_TIMEOUT_S = 1.0
RETRIES = 5


@dataclass
class Item:
    """One mission item, geodetic: lat/lon in degrees, alt in m (AMSL for MAV_FRAME_GLOBAL)."""

    command: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    frame: int = MAV_FRAME_GLOBAL
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, math.nan)  # param4 = yaw deg
    autocontinue: int = 1

    def send(self, link: VehicleLink, seq: int) -> None:
        p1, p2, p3, p4 = self.params
        link.mav.mission_item_int_send(
            link.target_system,
            link.target_component,
            seq,
            self.frame,
            self.command,
            1 if seq == 0 else 0,
            self.autocontinue,
            p1,
            p2,
            p3,
            p4,
            round(self.lat_deg * 1e7),
            round(self.lon_deg * 1e7),
            self.alt_m,
            MAV_MISSION_TYPE_MISSION,
        )


def waypoints_from_neu(points: list[tuple[float, ...]], home: GeoOrigin) -> list[Item]:
    """(north, east, up[, yaw_deg]) from home -> NAV_WAYPOINT items in MAV_FRAME_GLOBAL."""
    items = []
    for p in points:
        lat, lon, alt = home.ned_to_geodetic(p[0], p[1], -p[2])
        yaw = p[3] if len(p) > 3 else math.nan
        items.append(Item(MAV_CMD_NAV_WAYPOINT, lat, lon, alt, params=(0.0, 0.0, 0.0, yaw)))
    return items


def parse_waypoints(path: Path) -> list[tuple[float, ...]] | list[Item]:
    """A waypoint file -> NEU tuples (plain format) or Items (QGC WPL 110). UsageError with
    file:line on anything wrong; an empty file is an error too."""
    try:
        text = path.read_text()
    except OSError as e:
        raise UsageError(f"{path}: {e.strerror or e}") from None
    lines = text.splitlines()
    if lines and lines[0].strip().startswith("QGC WPL"):
        return _parse_wpl(path, lines)
    out: list[tuple[float, ...]] = []
    for i, raw in enumerate(lines, 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.replace(",", " ").split()
        if len(parts) not in (3, 4):
            raise UsageError(f"{path}:{i}: expected 'north east up [yaw_deg]', got {raw.strip()!r}")
        try:
            vals = tuple(float(v) for v in parts)
        except ValueError:
            raise UsageError(f"{path}:{i}: not a number in {raw.strip()!r}") from None
        if not all(math.isfinite(v) for v in vals):
            raise UsageError(f"{path}:{i}: values must be finite")
        out.append(vals)
    if not out:
        raise UsageError(f"{path}: no waypoints")
    return out


def _parse_wpl(path: Path, lines: list[str]) -> list[Item]:
    items = []
    for i, raw in enumerate(lines[1:], 2):
        if not raw.strip():
            continue
        f = raw.split("\t") if "\t" in raw else raw.split()
        if len(f) != 12:
            raise UsageError(f"{path}:{i}: a QGC WPL line has 12 fields, got {len(f)}")
        try:
            _, _cur, frame, cmd = (int(v) for v in f[:4])
            p = tuple(float(v) for v in f[4:8])
            lat, lon, alt = (float(v) for v in f[8:11])
            auto = int(f[11])
        except ValueError:
            raise UsageError(f"{path}:{i}: bad number") from None
        items.append(Item(cmd, lat, lon, alt, frame, p, auto))  # type: ignore[arg-type]
    if not items:
        raise UsageError(f"{path}: no mission items")
    return items


def write_wpl(items: list[Item], path: Path) -> None:
    rows = ["QGC WPL 110"]
    for seq, it in enumerate(items):
        f = [seq, 1 if seq == 0 else 0, it.frame, it.command, *it.params]
        f += [f"{it.lat_deg:.7f}", f"{it.lon_deg:.7f}", f"{it.alt_m:.3f}", it.autocontinue]
        rows.append("\t".join(str(v) for v in f))
    path.write_text("\n".join(rows) + "\n")


def _ack_text(m) -> str:
    return MAV_MISSION_RESULT.get(m.type, str(m.type))


def upload(link: VehicleLink, items: list[Item]) -> None:
    """Upload items; Rejected if the vehicle NACKs, NoVehicle/GsError on silence."""
    n = len(items)
    link.mav.mission_count_send(link.target_system, link.target_component, n, 0)
    last_sent: tuple[str, int] = ("count", -1)
    tries = 0
    deadline = time.monotonic() + link.timeout_s  # --timeout bounds the whole transfer
    types = ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"]
    while time.monotonic() < deadline:
        m = link.recv(types, ITEM_TIMEOUT_S)
        if m is None:
            tries += 1
            if tries > RETRIES:
                break
            if last_sent[0] == "count":
                link.mav.mission_count_send(link.target_system, link.target_component, n, 0)
            else:
                items[last_sent[1]].send(link, last_sent[1])
            continue
        if getattr(m, "mission_type", 0) != MAV_MISSION_TYPE_MISSION:
            continue
        if m.get_type() == "MISSION_ACK":
            if m.type == MAV_MISSION_ACCEPTED and (n == 0 or last_sent[1] == n - 1):
                return
            if m.type != MAV_MISSION_ACCEPTED:
                raise Rejected(f"mission upload rejected: {_ack_text(m)}")
            continue  # a stale ACK of an earlier transfer
        seq = m.seq
        if not 0 <= seq < n:
            raise GsError(f"vehicle asked for mission item {seq} of {n}")
        items[seq].send(link, seq)
        last_sent = ("item", seq)
        tries = 0
    after = "MISSION_COUNT" if last_sent[0] == "count" else f"item {last_sent[1]} of {n}"
    raise NoVehicle(
        f"mission upload: no answer after {after} (does the vehicle speak the mission protocol?)"
    )


def _attempts(link: VehicleLink):
    """RETRIES + 1 attempts, fewer if --timeout runs out first."""
    end = time.monotonic() + link.timeout_s
    for i in range(RETRIES + 1):
        if i and time.monotonic() >= end:
            return
        yield i


def download(link: VehicleLink) -> list[Item]:
    tgt = (link.target_system, link.target_component)
    count = None
    for _ in _attempts(link):
        link.mav.mission_request_list_send(*tgt, 0)
        m = link.recv("MISSION_COUNT", ITEM_TIMEOUT_S)
        if m is not None:
            count = m.count
            break
    if count is None:
        raise NoVehicle("mission download: no MISSION_COUNT")
    items: list[Item] = []
    for seq in range(count):
        for _ in _attempts(link):
            link.mav.mission_request_int_send(*tgt, seq, 0)
            m = link.wait_for(lambda m, s=seq: m.seq == s, "MISSION_ITEM_INT", ITEM_TIMEOUT_S)
            if m is not None:
                break
        else:
            raise NoVehicle(f"mission download: no item {seq} of {count}")
        items.append(
            Item(
                m.command,
                m.x * 1e-7,
                m.y * 1e-7,
                m.z,
                m.frame,
                (m.param1, m.param2, m.param3, m.param4),
                m.autocontinue,
            )
        )
    link.mav.mission_ack_send(*tgt, MAV_MISSION_ACCEPTED, 0)
    return items


def clear(link: VehicleLink) -> None:
    for _ in _attempts(link):
        link.mav.mission_clear_all_send(link.target_system, link.target_component, 0)
        m = link.recv("MISSION_ACK", ITEM_TIMEOUT_S)
        if m is not None:
            if m.type != MAV_MISSION_ACCEPTED:
                raise Rejected(f"mission clear rejected: {_ack_text(m)}")
            return
    raise NoVehicle("mission clear: no MISSION_ACK")
