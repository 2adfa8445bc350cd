"""The MAVLink log protocol (LOG_REQUEST_LIST / LOG_REQUEST_DATA / LOG_REQUEST_END /
LOG_ERASE), as PX4's mavlink_log_handler serves its ULogs: what MAVSDK's log_files and
QGroundControl's log download use.

Wired by autopilot/onboard.py (the GCS router's LOG_ handler and a ticking service):
- LOG_REQUEST_LIST(start, end): the logs under the log folder (`<date>/<time>.ulg`, sorted,
  so oldest first), ids from 0 as PX4; one LOG_ENTRY each (num_logs, last_log_num = the
  highest id), paced. No logs: one LOG_ENTRY with id 0, num_logs 0 (the spec's answer; PX4
  sends nothing and a client waits for its timeout).
- LOG_REQUEST_DATA(id, ofs, count): LOG_DATA of up to 90 bytes each from ofs, paced, until
  ofs + count or the end of the file as it is now (a log being written grows: asking again
  from where a download stopped resumes it, and every byte served is final, the writer only
  appends). An offset at or past the end gets one LOG_DATA with count 0 (ArduPilot's end
  marker; PX4 sends nothing). An unknown id gets nothing, as from PX4.
- LOG_REQUEST_END stops sending; LOG_ERASE deletes every log but the one being written.
Replies go to the requester only. One transfer at a time per server, as PX4.
"""

from __future__ import annotations

import calendar
import contextlib
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

LOG_DATA_LEN = 90
ENTRIES_PER_TICK = 20
DATA_PER_TICK = 20  # x 90 B per 5 ms housekeeping: ~360 kB/s
LOG_DATA_FRAME_BYTES = 12 + 97 + 13  # a LOG_DATA frame (id, ofs, count, 90 bytes), signed


@dataclass
class _Transfer:
    ep: Any
    addr: Any
    log_id: int
    path: Path
    offset: int
    end: int


def log_time_utc(path: Path) -> int:
    """Seconds since 1970 of a log named <YYYY-MM-DD>/<HH_MM_SS>[_k].ulg; else its mtime."""
    m = re.fullmatch(r"(\d{4})-(\d\d)-(\d\d)", path.parent.name)
    n = re.match(r"(\d\d)_(\d\d)_(\d\d)", path.stem)
    if m and n:
        with contextlib.suppress(ValueError, OverflowError):
            parts = (*map(int, m.groups()), *map(int, n.groups()))
            return calendar.timegm((*parts, 0, 0, 0))
    try:
        return int(path.stat().st_mtime)
    except OSError:
        return 0


class LogServer:
    def __init__(
        self,
        log_dir: Path,
        sysid: int,
        compid: int = 1,
        busy: Callable[[], Path | None] = lambda: None,
    ) -> None:
        self.log_dir = Path(log_dir)
        self.sysid, self.compid = sysid, compid
        self.busy = busy  # the log being written now (never erased)
        self.logs: list[Path] | None = None
        self._entries: list[tuple[Any, Any, int, int]] = []  # (ep, addr, id, last)
        self._transfer: _Transfer | None = None

    def scan(self) -> list[Path]:
        if not self.log_dir.is_dir():
            return []
        return sorted(p for p in self.log_dir.glob("*/*.ulg") if p.is_file() and not p.is_symlink())

    def handle(self, ep: Any, msg: Any) -> bool:
        kind = msg.get_type()
        if kind not in ("LOG_REQUEST_LIST", "LOG_REQUEST_DATA", "LOG_REQUEST_END", "LOG_ERASE"):
            return False
        if msg.target_system not in (0, self.sysid) or msg.target_component not in (0, self.compid):
            return True
        addr = getattr(msg, "_quadsil_addr", None)
        if kind == "LOG_REQUEST_LIST":
            self.logs = self.scan()
            n = len(self.logs)
            last = min(int(msg.end), n - 1)
            self._entries = [(ep, addr, i, last) for i in range(int(msg.start), last + 1)]
            if not n:
                self._entries = [(ep, addr, -1, 0)]
        elif kind == "LOG_REQUEST_DATA":
            self._start_data(ep, addr, int(msg.id), int(msg.ofs), int(msg.count))
        elif kind == "LOG_REQUEST_END":
            self._transfer = None
        else:
            self._erase()
        return True

    def _start_data(self, ep: Any, addr: Any, log_id: int, ofs: int, count: int) -> None:
        if self.logs is None:
            self.logs = self.scan()
        if not 0 <= log_id < len(self.logs):
            self._transfer = None
            return
        path = self.logs[log_id]
        try:
            size = path.stat().st_size
        except OSError:
            self._transfer = None
            return
        self._transfer = _Transfer(ep, addr, log_id, path, ofs, min(size, ofs + count))

    def _erase(self) -> None:
        keep = self.busy()
        for p in self.scan():
            if keep is None or p.resolve() != keep.resolve():
                with contextlib.suppress(OSError):
                    p.unlink()
        for d in self.log_dir.glob("*/"):
            with contextlib.suppress(OSError):
                d.rmdir()  # only the empty ones go
        self.logs, self._transfer = None, None

    def tick(self, now_wall: float) -> None:
        for _ in range(min(ENTRIES_PER_TICK, len(self._entries))):
            ep, addr, i, last = self._entries.pop(0)
            with self._only(ep, addr):
                if i < 0:
                    ep.mav.log_entry_send(0, 0, 0, 0, 0)
                    continue
                p = (self.logs or [])[i]
                try:
                    size = p.stat().st_size
                except OSError:
                    size = 0
                ep.mav.log_entry_send(i, len(self.logs or []), last, log_time_utc(p), size)
        tr = self._transfer
        if tr is None:
            return
        try:
            with tr.path.open("rb") as f, self._only(tr.ep, tr.addr):
                if tr.offset >= tr.end:
                    ep_send_data(tr.ep, tr.log_id, tr.offset, b"")
                    self._transfer = None
                    return
                f.seek(tr.offset)
                room = getattr(tr.ep, "can_send", None)  # a radio: no faster than its line
                for _ in range(DATA_PER_TICK):
                    if room is not None and not room(LOG_DATA_FRAME_BYTES):
                        break
                    chunk = f.read(min(LOG_DATA_LEN, tr.end - tr.offset))
                    if not chunk:
                        break
                    ep_send_data(tr.ep, tr.log_id, tr.offset, chunk)
                    tr.offset += len(chunk)
                    if tr.offset >= tr.end:
                        break
        except OSError:
            self._transfer = None
            return
        if tr.offset >= tr.end:
            self._transfer = None

    @staticmethod
    def _only(ep: Any, addr: Any):
        only = getattr(ep.link, "only", None)
        return only(addr) if only is not None else contextlib.nullcontext()


def ep_send_data(ep: Any, log_id: int, ofs: int, chunk: bytes) -> None:
    ep.mav.log_data_send(log_id, ofs, len(chunk), chunk.ljust(LOG_DATA_LEN, b"\0"))
