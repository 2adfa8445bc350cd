"""Wires the onboard file services into an Autopilot: MAVLink FTP with the component metadata
(always), and with a log folder the flight log (a ULog per armed flight), served over FTP
(/log) and over the log protocol (LOG_REQUEST_*)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from autopilot.flightlog import FlightLog
from autopilot.mavlink.ftp_service import FtpService
from autopilot.mavlink.log_server import LogServer


def attach(ap: Any, log_dir: Path | None = None, log_rate_hz: float = 100.0) -> FlightLog | None:
    """Add the services to `ap.services`; with `log_dir`, the flight log on `ap.on_tick`
    (returned, to close at exit)."""
    ap.services.append(FtpService(ap.sysid, log_dir=log_dir))
    if log_dir is None:
        return None
    store = getattr(ap.param_server, "store", None)
    flog = FlightLog(Path(log_dir), log_rate_hz, params=store)
    ap.services.append(LogServer(Path(log_dir), ap.sysid, busy=lambda: flog.current))
    previous = ap.on_tick

    def on_tick(a: Any) -> None:
        flog.on_tick(a)
        if previous is not None:
            previous(a)

    ap.on_tick = on_tick
    return flog
