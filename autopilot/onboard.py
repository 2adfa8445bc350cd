"""Wires the onboard file services into an Autopilot: MAVLink FTP with the component metadata
(always), and with a log folder the flight log (a ULog per armed flight), served over FTP
(/log) and over the log protocol (LOG_REQUEST_*).

Through the Autopilot's GCS router (FILE_TRANSFER_PROTOCOL and LOG_* handlers, ticking
services: bursts, listings, log data), its command service (MAV_CMD_REQUEST_MESSAGE also
answers COMPONENT_METADATA / COMPONENT_INFORMATION) and its after-tick hooks (the flight log).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from autopilot.flightlog import FlightLog
from autopilot.mavlink.ftp_service import FtpService
from autopilot.mavlink.log_server import LogServer

MAV_CMD_REQUEST_MESSAGE = 512


def attach(ap: Any, log_dir: Path | None = None, log_rate_hz: float = 100.0) -> FlightLog | None:
    """Add the services; with `log_dir`, the flight log on the tick (returned, to close at
    exit)."""
    store = getattr(ap.param_server, "store", None)
    services: list[Any] = [FtpService(ap.sysid, log_dir=log_dir, params=store)]
    flog = None
    if log_dir is not None:
        flog = FlightLog(Path(log_dir), log_rate_hz, params=store)
        services.append(LogServer(Path(log_dir), ap.sysid, busy=lambda: flog.current))
    _attach_router(ap, ap.router, services)
    if flog is not None:
        flog.prime(ap)
        ap.after_tick.append(flog.on_tick)
    return flog


def _attach_router(ap: Any, router: Any, services: list[Any]) -> None:
    ftp = services[0]
    router.on("FILE_TRANSFER_PROTOCOL", lambda ep, msg, now: ftp.handle(ep, msg))
    for sv in services[1:]:
        router.on_prefix("LOG_", lambda ep, msg, now, sv=sv: sv.handle(ep, msg))
    for sv in services:
        router.add(sv)
    cmds = ap.commands
    plain = cmds.handlers[MAV_CMD_REQUEST_MESSAGE]

    def request_message(v: Any, ep: Any, p: list[float], frame: int) -> tuple[int, str]:
        if p[0] == p[0] and abs(p[0]) < 2**24 and ftp.request(ep, int(p[0]), v.time_boot_ms()):
            return 0, ""  # MAV_RESULT_ACCEPTED: COMPONENT_METADATA / _INFORMATION sent
        return plain(v, ep, p, frame)

    cmds.register(MAV_CMD_REQUEST_MESSAGE, request_message)
