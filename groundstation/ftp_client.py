"""A small MAVLink FTP client (mavlink.io's FTP spec): read one file into memory, with
OpenFileRO, ReadFile and TerminateSession, each request re-sent on a lost reply (the
server answers a re-sent request again). What `gs param list` uses to fetch the vehicle's
component metadata; written here rather than using pymavlink's mavftp, which is GPL-3.0 and
built around MAVProxy's loop.

`read_file(link, path)` -> bytes; GsError with the NAK's reason when the vehicle refuses.
"""

from __future__ import annotations

import contextlib
import struct
import time

from groundstation.link import GsError, VehicleLink
from quadsil.ftp_wire import (
    ACK,
    ERR_EOF,
    ERROR_NAMES,
    HEADER,
    MAX_DATA,
    NAK,
    OPEN_RO,
    PAYLOAD_LEN,
    READ,
    TERMINATE,
)

REPLY_TIMEOUT_S = 0.5
RETRIES = 4
MAX_FILE = 4 << 20


class FtpClient:
    def __init__(self, link: VehicleLink) -> None:
        self.link = link
        self.seq = 0

    def _request(self, op: int, session: int = 0, offset: int = 0, data: bytes = b"",
                 size: int | None = None) -> tuple[int, int, bytes, int]:  # fmt: skip
        """One request and its reply: (opcode, session, data, offset)."""
        lk = self.link
        self.seq = (self.seq + 1) & 0xFFFF
        n = len(data) if size is None else size
        payload = (HEADER.pack(self.seq, session, op, n, 0, 0, offset) + data).ljust(
            PAYLOAD_LEN, b"\0"
        )
        want = (self.seq + 1) & 0xFFFF
        for _ in range(RETRIES + 1):
            lk.mav.file_transfer_protocol_send(0, lk.target_system, lk.target_component, payload)
            end = time.monotonic() + REPLY_TIMEOUT_S
            while (left := end - time.monotonic()) > 0:
                m = lk.recv("FILE_TRANSFER_PROTOCOL", left)
                if m is None:
                    break
                raw = bytes(m.payload)
                seq, sess, opcode, size_, req, _, off = HEADER.unpack_from(raw)
                if seq == want and req == op and opcode in (ACK, NAK):
                    return opcode, sess, raw[HEADER.size : HEADER.size + size_], off
        raise GsError(f"no FTP reply from the vehicle (opcode {op}, {RETRIES + 1} tries)")

    def read_file(self, path: str) -> bytes:
        opcode, session, data, _ = self._request(OPEN_RO, data=path.encode())
        if opcode == NAK:
            raise GsError(f"FTP {path}: {ERROR_NAMES.get(data[0] if data else 0, 'refused')}")
        (size,) = struct.unpack("<I", data[:4].ljust(4, b"\0"))
        if size > MAX_FILE:
            raise GsError(f"FTP {path}: {size} bytes is too large")
        out = bytearray()
        try:
            while len(out) < size:
                opcode, _, data, _ = self._request(READ, session, len(out), size=MAX_DATA)
                if opcode == NAK:
                    if data and data[0] == ERR_EOF:
                        break
                    raise GsError(
                        f"FTP {path}: {ERROR_NAMES.get(data[0] if data else 0, 'refused')}"
                    )
                if not data:
                    break
                out += data
        finally:
            with contextlib.suppress(GsError):  # the session times out on the vehicle anyway
                self._request(TERMINATE, session)
        return bytes(out)


def read_file(link: VehicleLink, path: str) -> bytes:
    return FtpClient(link).read_file(path)
