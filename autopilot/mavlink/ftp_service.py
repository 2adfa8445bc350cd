"""The GCS-side shell of the FTP server and of component metadata: FILE_TRANSFER_PROTOCOL in,
replies out to the requester only; burst packets paced by the loop's housekeeping; and
MAV_CMD_REQUEST_MESSAGE for COMPONENT_METADATA / COMPONENT_INFORMATION.

Wired by autopilot/onboard.py: `handle(ep, msg) -> bool` is the GCS router's handler of
FILE_TRANSFER_PROTOCOL, `tick(now_wall)` runs with the router's services, `request(ep, msg_id,
time_boot_ms) -> bool` answers MAV_CMD_REQUEST_MESSAGE first. One FtpServer per GCS link, as
PX4 runs one per MAVLink instance; the served tree is shared.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from autopilot.mavlink import param_pack
from autopilot.mavlink.ftp import FtpServer, Tree
from autopilot.mavlink.metadata import ComponentMetadata
from quadsil import component_info

# Per housekeeping call (every 5 ms of wall time): 10 x 239 B is ~480 kB/s per link, a
# download of the 42 kB parameter metadata in ~0.1 s, and ~0.3 ms of the loop per call.
BURST_PER_TICK = 10


class FtpService:
    def __init__(
        self,
        sysid: int,
        compid: int = 1,
        log_dir: Path | None = None,
        metadata: ComponentMetadata | None = None,
        clock: Callable[[], float] = time.monotonic,
        params: Any = None,
    ) -> None:
        self.sysid, self.compid = sysid, compid
        self.tree = Tree()
        self.metadata = metadata or ComponentMetadata()
        self.metadata.serve(self.tree)
        if log_dir is not None:
            self.tree.mount("log", Path(log_dir))
        if params is not None:  # a ParamStore: ArduPilot's packed file, for MAVProxy
            self.tree.add_queried(param_pack.PATH, lambda query: param_pack.build(params, query))
        self.clock = clock
        self._servers: dict[int, tuple[Any, FtpServer]] = {}
        self.ignored = 0

    def server(self, ep: Any) -> FtpServer:
        key = id(ep)
        if key not in self._servers:
            self._servers[key] = (ep, FtpServer(self.tree, self.clock))
        return self._servers[key][1]

    def handle(self, ep: Any, msg: Any) -> bool:
        if msg.get_type() != "FILE_TRANSFER_PROTOCOL":
            return False
        if msg.target_system not in (0, self.sysid) or msg.target_component not in (0, self.compid):
            self.ignored += 1  # another vehicle's or another component's
            return True
        who = (msg.get_srcSystem(), msg.get_srcComponent(), getattr(msg, "_quadsil_addr", None))
        for reply in self.server(ep).handle(who, bytes(msg.payload)):
            self._send(ep, who, reply)
        return True

    def tick(self, now_wall: float) -> None:
        for ep, srv in self._servers.values():
            if not srv.sessions:
                continue
            for who, reply in srv.burst(BURST_PER_TICK):
                self._send(ep, who, reply)

    @staticmethod
    def _send(ep: Any, who: tuple, payload: bytes) -> None:
        only = getattr(ep.link, "only", None)
        with only(who[2]) if only is not None else contextlib.nullcontext():
            ep.mav.file_transfer_protocol_send(0, who[0], who[1], payload)

    def request(self, ep: Any, msg_id: int, time_boot_ms: int) -> bool:
        """MAV_CMD_REQUEST_MESSAGE of COMPONENT_METADATA / COMPONENT_INFORMATION (as PX4:
        the general metadata file's mftp:// URI and CRC). False: not one of ours."""
        md = self.metadata
        if msg_id == component_info.COMPONENT_METADATA:
            m = component_info.ComponentMetadata(time_boot_ms, md.general_crc, md.general_uri)
        elif msg_id == component_info.COMPONENT_INFORMATION:
            m = component_info.ComponentInformation(
                time_boot_ms, md.general_crc, md.general_uri, 0, ""
            )
        else:
            return False
        ep.mav.send(m)
        return True

    def close(self) -> None:
        for _, srv in self._servers.values():
            srv.close()
