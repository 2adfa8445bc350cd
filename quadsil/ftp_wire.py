"""MAVLink FTP on the wire (mavlink.io's FTP spec, as PX4's mavlink_ftp): the payload layout
of FILE_TRANSFER_PROTOCOL, the opcodes, the NAK error codes and MAVLink's CRC32. Shared by the
autopilot's server (autopilot/mavlink/ftp.py) and gs's client (groundstation/ftp_client.py).
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

PAYLOAD_LEN = 251  # FILE_TRANSFER_PROTOCOL.payload
# seq, session, opcode, size, req_opcode, burst_complete, padding, offset
HEADER = struct.Struct("<HBBBBBxI")
MAX_DATA = PAYLOAD_LEN - HEADER.size  # 239

# Opcodes (spec / PX4's MavlinkFTP::Opcode)
NONE, TERMINATE, RESET, LIST, OPEN_RO, READ = 0, 1, 2, 3, 4, 5
CREATE, WRITE, REMOVE, MKDIR, RMDIR, OPEN_WO, TRUNCATE, RENAME = 6, 7, 8, 9, 10, 11, 12, 13
CRC32, BURST = 14, 15
ACK, NAK = 128, 129
WRITE_OPS = frozenset({CREATE, WRITE, REMOVE, MKDIR, RMDIR, OPEN_WO, TRUNCATE, RENAME})

# NAK error codes (payload data[0]; FailErrno carries errno in data[1])
ERR_FAIL, ERR_FAIL_ERRNO, ERR_INVALID_SIZE, ERR_INVALID_SESSION = 1, 2, 3, 4
ERR_NO_SESSIONS, ERR_EOF, ERR_UNKNOWN_COMMAND, ERR_EXISTS = 5, 6, 7, 8
ERR_PROTECTED, ERR_NOT_FOUND = 9, 10

ERROR_NAMES = {
    ERR_FAIL: "failure",
    ERR_FAIL_ERRNO: "failure (errno)",
    ERR_INVALID_SIZE: "invalid data size",
    ERR_INVALID_SESSION: "invalid session",
    ERR_NO_SESSIONS: "no sessions available",
    ERR_EOF: "end of file",
    ERR_UNKNOWN_COMMAND: "unknown command",
    ERR_EXISTS: "file exists",
    ERR_PROTECTED: "file protected",
    ERR_NOT_FOUND: "file not found",
}


@dataclass
class Payload:
    """The FTP header and data of one FILE_TRANSFER_PROTOCOL payload."""

    seq: int = 0
    session: int = 0
    opcode: int = 0
    size: int = 0
    req_opcode: int = 0
    burst_complete: int = 0
    offset: int = 0
    data: bytes = b""

    @classmethod
    def parse(cls, raw: bytes) -> Payload:
        raw = bytes(raw).ljust(PAYLOAD_LEN, b"\0")[:PAYLOAD_LEN]
        seq, session, op, size, req, burst, offset = HEADER.unpack_from(raw)
        return cls(seq, session, op, size, req, burst, offset, raw[HEADER.size :])

    def pack(self) -> bytes:
        head = HEADER.pack(
            self.seq & 0xFFFF,
            self.session,
            self.opcode,
            self.size,
            self.req_opcode,
            self.burst_complete,
            self.offset & 0xFFFFFFFF,
        )
        return (head + self.data[: self.size]).ljust(PAYLOAD_LEN, b"\0")

    def path(self) -> str:
        """The data as a NUL-terminated string (within `size`), as PX4 reads it."""
        text = self.data[: min(self.size, MAX_DATA)].split(b"\0", 1)[0]
        return text.decode("utf-8", errors="replace")


def crc32_mavlink(data: bytes, crc: int = 0) -> int:
    """MAVLink's / PX4's CRC32 (crc32part: reflected 0xEDB88320, start 0, no final xor);
    zlib's CRC32 with the initial and final inversions undone."""
    return ~zlib.crc32(data, ~crc & 0xFFFFFFFF) & 0xFFFFFFFF
