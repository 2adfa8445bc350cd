"""The same MAVLink FTP exchanges against PX4 SITL (sih, from ../shared/peers) and against
quadsil: each answer (ACK/NAK, error code, seq) must be PX4's, except the differences listed
as intended in docs/mavlink.md (INTENDED below).

Both are talked to on their API link (PX4 instance `px4_ftp`: udpin 14540+i), with one raw
pymavlink connection and one receive loop.
"""

from __future__ import annotations

import struct
import time

import pytest

from autopilot.mavlink import ftp
from autopilot.mavlink.ftp import Payload
from tests import peers
from tests.conftest import free_udp_port
from tests.support.procs import mavutil
from tests.support.protocol import vehicle

pytestmark = pytest.mark.e2e

INSTANCE = peers.INSTANCES["px4_ftp"]
META = "etc/extras/component_general.json.xz"  # PX4 serves it; so do we (and the .json)

# (name, opcode, path, session, size, offset): requests whose answer is compared
EXCHANGES = [
    ("none", ftp.NONE, "", 0, 0, 0),
    ("reset", ftp.RESET, "", 0, 0, 0),
    ("mavproxy param.pck", ftp.OPEN_RO, "@PARAM/param.pck?withdefaults=1", 0, None, 0),
    ("open missing", ftp.OPEN_RO, "/no_such_file.txt", 0, None, 0),
    ("list missing", ftp.LIST, "/no_such_dir", 0, None, 0),
    ("crc missing", ftp.CRC32, "/no_such_file.txt", 0, None, 0),
    ("read no session", ftp.READ, "", 0, 100, 0),
    ("terminate no session", ftp.TERMINATE, "", 0, 0, 0),
    ("unknown opcode", 200, "", 0, 0, 0),
    ("size too large", ftp.LIST, "/", 0, 240, 0),
    ("open metadata", ftp.OPEN_RO, META, 0, None, 0),
    ("read past eof", ftp.READ, "", 0, 100, 10_000_000),
    ("read", ftp.READ, "", 0, 239, 0),
    ("open twice", ftp.OPEN_RO, META, 0, None, 0),
    ("terminate", ftp.TERMINATE, "", 0, 0, 0),
    ("crc metadata", ftp.CRC32, META, 0, None, 0),
    ("create file", ftp.CREATE, "/ftp_probe.txt", 0, None, 0),
    ("remove file", ftp.REMOVE, "/ftp_probe.txt", 0, None, 0),
    ("mkdir", ftp.MKDIR, "/ftp_probe_dir", 0, None, 0),
    ("rmdir", ftp.RMDIR, "/ftp_probe_dir", 0, None, 0),
]
# Where quadsil answers differently on purpose (docs/mavlink.md, "MAVLink FTP"):
# - writes: PX4 SITL writes into its working folder; quadsil is read-only (FileProtected);
# - "open twice": PX4 has one session per link (NoSessionsAvailable); quadsil has 4, so a
#   second client on the link can download meanwhile;
# - "mavproxy param.pck": PX4 has no such file (FileNotFound); quadsil serves ArduPilot's
#   packed parameter file, so MAVProxy knows every parameter one download after connecting.
INTENDED = {
    "mavproxy param.pck": ((ftp.NAK, ftp.ERR_NOT_FOUND), (ftp.ACK, None)),
    "create file": ((ftp.ACK, None), (ftp.NAK, ftp.ERR_PROTECTED)),
    "remove file": ((ftp.ACK, None), (ftp.NAK, ftp.ERR_PROTECTED)),
    "mkdir": ((ftp.ACK, None), (ftp.NAK, ftp.ERR_PROTECTED)),
    "rmdir": ((ftp.ACK, None), (ftp.NAK, ftp.ERR_PROTECTED)),
    "open twice": ((ftp.NAK, ftp.ERR_NO_SESSIONS), (ftp.ACK, None)),
}


class Probe:
    """Raw FTP requests on one pymavlink connection; one reply each (or None)."""

    def __init__(self, url: str) -> None:
        self.conn = mavutil.mavlink_connection(url, source_system=245, source_component=190)
        self.conn.mav.robust_parsing = True
        self.seq = 100
        self.target = 1

    def wait_heartbeat(self, timeout: float) -> None:
        m = self.conn.wait_heartbeat(timeout=timeout)
        assert m is not None, "no HEARTBEAT"
        self.target = m.get_srcSystem()

    def ask(self, op: int, path: str = "", session: int = 0, size: int | None = None,
            offset: int = 0, timeout: float = 2.0) -> Payload | None:  # fmt: skip
        data = path.encode()
        self.seq += 1
        p = Payload(seq=self.seq, session=session, opcode=op,
                    size=len(data) if size is None else size, offset=offset, data=data)  # fmt: skip
        raw = bytearray(p.pack())
        raw[4] = p.size  # a size above 239 goes out as it is (pack() would cut the data)
        self.conn.mav.file_transfer_protocol_send(0, self.target, 1, bytes(raw))
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = self.conn.recv_match(type="FILE_TRANSFER_PROTOCOL", blocking=True, timeout=0.2)
            if m is None:
                continue
            r = Payload.parse(bytes(m.payload))
            if r.seq == (self.seq + 1) & 0xFFFF:
                return r
        return None

    def run(self) -> dict[str, tuple[int, int | None, Payload]]:
        out, session = {}, 0
        for name, op, path, _, size, offset in EXCHANGES:
            r = self.ask(op, path, session, size, offset)
            assert r is not None, f"{name}: no answer"
            assert r.req_opcode == op and r.seq == self.seq + 1, (name, r)
            code = r.data[0] if r.opcode == ftp.NAK else None
            out[name] = (r.opcode, code, r)
            if name == "open metadata" and r.opcode == ftp.ACK:
                session = r.session
            elif name == "mavproxy param.pck" and r.opcode == ftp.ACK:
                self.ask(ftp.TERMINATE, session=r.session)  # quadsil serves it: close again
        return out

    def resend_same(self) -> tuple[Payload | None, Payload | None]:
        """The same OpenFileRO twice (same seq): a lost ACK; the second answer must be the
        first again, not NoSessionsAvailable."""
        self.ask(ftp.RESET)
        first = self.ask(ftp.OPEN_RO, META)
        self.seq -= 1
        again = self.ask(ftp.OPEN_RO, META)
        self.ask(ftp.RESET)
        return first, again

    def read_all(self, path: str) -> bytes:
        r = self.ask(ftp.OPEN_RO, path)
        assert r is not None and r.opcode == ftp.ACK, r
        size, session, out = struct.unpack("<I", r.data[:4])[0], r.session, bytearray()
        while len(out) < size:
            d = self.ask(ftp.READ, session=session, size=239, offset=len(out))
            assert d is not None and d.opcode == ftp.ACK, d
            out += d.data[: d.size]
        self.ask(ftp.TERMINATE, session=session)
        return bytes(out)

    def close(self) -> None:
        self.conn.close()


def _exchanges(probe: Probe) -> tuple[dict, tuple, bytes, int]:
    probe.ask(ftp.RESET)
    answers = probe.run()
    probe.ask(ftp.RESET)
    resend = probe.resend_same()
    data = probe.read_all(META)
    crc = probe.ask(ftp.CRC32, META)
    assert crc is not None and crc.opcode == ftp.ACK
    return answers, resend, data, struct.unpack("<I", crc.data[:4])[0]


def test_ftp_answers_are_px4s(tmp_path) -> None:
    peers.require_px4()
    port = 14540 + INSTANCE
    with peers.px4("sihsim_quadx", INSTANCE, tmp_path / "px4"):
        probe = Probe(f"udpin:127.0.0.1:{port}")
        try:
            probe.wait_heartbeat(60)
            px4 = _exchanges(probe)
        finally:
            probe.close()
    api = free_udp_port()
    (tmp_path / "qs").mkdir()
    with vehicle(tmp_path / "qs", api_port=api):
        probe = Probe(f"udpin:127.0.0.1:{api}")
        try:
            probe.wait_heartbeat(30)
            ours = _exchanges(probe)
        finally:
            probe.close()

    diffs = []
    for name, *_ in EXCHANGES:
        a, b = px4[0][name][:2], ours[0][name][:2]
        if name in INTENDED:
            assert (a, b) == INTENDED[name], (name, a, b)
        elif a != b:
            diffs.append((name, a, b))
    assert not diffs, f"answers unlike PX4's (name, PX4, quadsil): {diffs}"
    for first, again in (px4[1], ours[1]):
        assert first is not None and again is not None
        assert first.opcode == ftp.ACK and again.pack() == first.pack()
    # CalcFileCRC32 is the same CRC as PX4's: each side's CRC matches its own file's bytes
    for data, crc in ((px4[2], px4[3]), (ours[2], ours[3])):
        assert ftp.crc32_mavlink(data) == crc
