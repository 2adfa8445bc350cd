"""Onboard flight logs over MAVLink: LOG_REQUEST_LIST / LOG_ENTRY and LOG_REQUEST_DATA /
LOG_DATA (PX4's ULog files; quadsil's autopilot serves its own the same way).

Download is resumable: bytes go to `OUT.part` at their offset and the byte ranges received
so far to `OUT.part.json` (rewritten atomically after every batch), so an interrupted
download (Ctrl-C, a lost link, a killed gs) asks only for what is missing the next time,
and `OUT` appears (an atomic rename) only when every byte of the listed size is there:
there is never a truncated `OUT`.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from groundstation.link import GsError, NoVehicle, UsageError, VehicleLink

LOG_DATA_BYTES = 90  # payload of one LOG_DATA
REQUEST_BYTES = 90 * 512  # asked for at once (PX4 streams a request as LOG_DATA messages)
REPLY_TIMEOUT_S = 1.5  # no LOG_DATA for this long: ask again for what is missing
RETRIES = 5


@dataclass(frozen=True)
class LogEntry:
    id: int
    size_bytes: int
    time_utc: int  # s since 1970, 0 when the vehicle has no clock
    num_logs: int


def list_logs(link: VehicleLink, timeout_s: float = 5.0) -> list[LogEntry]:
    """Every log the vehicle lists (LOG_ENTRY for ids 0..0xffff), sorted by id."""
    got: dict[int, LogEntry] = {}
    for _ in range(RETRIES):
        link.mav.log_request_list_send(link.target_system, link.target_component, 0, 0xFFFF)
        end = time.monotonic() + timeout_s
        total = None
        while time.monotonic() < end:
            m = link.recv("LOG_ENTRY", min(1.0, end - time.monotonic()))
            if m is None:
                if total is not None:
                    break  # the list stopped coming: ask again for the rest
                continue
            total = m.num_logs
            if m.num_logs == 0:
                return []
            got[m.id] = LogEntry(m.id, m.size, m.time_utc, m.num_logs)
            if len(got) >= total:
                return sorted(got.values(), key=lambda e: e.id)
        if total is None:
            continue
    if not got:
        raise NoVehicle("no LOG_ENTRY answer to LOG_REQUEST_LIST (the vehicle serves no logs?)")
    return sorted(got.values(), key=lambda e: e.id)


def _merge(ranges: list[list[int]]) -> list[list[int]]:
    out: list[list[int]] = []
    for a, b in sorted(ranges):
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return out


def missing(ranges: list[list[int]], size: int) -> list[tuple[int, int]]:
    """The [start, end) byte ranges of 0..size not in `ranges` (merged, sorted)."""
    out, pos = [], 0
    for a, b in _merge(ranges):
        if a > pos:
            out.append((pos, min(a, size)))
        pos = max(pos, b)
    if pos < size:
        out.append((pos, size))
    return [(a, b) for a, b in out if b > a]


@dataclass
class Download:
    """The state of one download on disk: OUT.part + OUT.part.json."""

    out: Path
    log_id: int
    size: int
    ranges: list[list[int]]

    @property
    def part(self) -> Path:
        return self.out.with_name(self.out.name + ".part")

    @property
    def state(self) -> Path:
        return self.out.with_name(self.out.name + ".part.json")

    @classmethod
    def open(cls, out: Path, entry: LogEntry) -> Download:
        d = cls(out, entry.id, entry.size_bytes, [])
        try:
            st = json.loads(d.state.read_text())
            if st.get("id") == entry.id and st.get("size") == entry.size_bytes and d.part.exists():
                d.ranges = _merge([[int(a), int(b)] for a, b in st["ranges"]])
        except (OSError, ValueError, KeyError, TypeError):
            d.ranges = []  # nothing (usable) to resume from: start over
        if not d.ranges:
            d.part.write_bytes(b"")
        return d

    @property
    def have(self) -> int:
        return sum(b - a for a, b in self.ranges)

    def save(self) -> None:
        tmp = self.state.with_suffix(".tmp")
        tmp.write_text(json.dumps({"id": self.log_id, "size": self.size, "ranges": self.ranges}))
        os.replace(tmp, self.state)

    def finish(self) -> None:
        os.replace(self.part, self.out)
        self.state.unlink(missing_ok=True)


def download(
    link: VehicleLink,
    log_id: int,
    out: Path,
    on_progress: Callable[[int, int], None] | None = None,
    entries: list[LogEntry] | None = None,
) -> tuple[int, int]:
    """Fetch log `log_id` to `out`, resuming an earlier partial download. Returns (bytes
    fetched now, size)."""
    entries = entries if entries is not None else list_logs(link)
    entry = next((e for e in entries if e.id == log_id), None)
    if entry is None:
        known = ", ".join(str(e.id) for e in entries) or "none"
        raise UsageError(f"no log {log_id} on the vehicle (logs: {known})")
    d = Download.open(out, entry)
    start_have = d.have
    with open(d.part, "r+b") as f:
        stalls = 0
        while True:
            gaps = missing(d.ranges, d.size)
            if not gaps:
                break
            a, b = gaps[0]
            count = min(b - a, REQUEST_BYTES)
            link.mav.log_request_data_send(
                link.target_system, link.target_component, log_id, a, count
            )
            got_any = False
            end = time.monotonic() + REPLY_TIMEOUT_S
            while time.monotonic() < end:
                m = link.recv("LOG_DATA", max(0.0, end - time.monotonic()))
                if m is None or m.id != log_id:
                    continue
                n = min(m.count, LOG_DATA_BYTES, d.size - m.ofs)
                if n <= 0:
                    continue
                f.seek(m.ofs)
                f.write(bytes(m.data[:n]))
                d.ranges = _merge([*d.ranges, [m.ofs, m.ofs + n]])
                got_any = True
                end = time.monotonic() + REPLY_TIMEOUT_S
                if m.ofs + n >= a + count:
                    break
            f.flush()
            d.save()
            if on_progress:
                on_progress(d.have, d.size)
            stalls = 0 if got_any else stalls + 1
            if stalls > RETRIES:
                raise GsError(
                    f"log {log_id}: no LOG_DATA after {RETRIES + 1} requests at byte {a}; "
                    f"{d.have} of {d.size} bytes kept in {d.part} (run again to resume)"
                )
    link.mav.log_request_end_send(link.target_system, link.target_component)
    d.finish()
    return d.have - start_have, d.size
