"""The MAVLink FTP server's state machine (autopilot.mavlink.ftp), without sockets."""

from __future__ import annotations

import errno
import os
import random
import struct
import zlib

import pytest

from autopilot.mavlink import ftp
from autopilot.mavlink.ftp import FtpServer, Payload, Tree

WHO, OTHER = (255, 190, ("127.0.0.1", 5000)), (245, 190, ("127.0.0.1", 5001))


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def server(tmp_path):
    logs = tmp_path / "log"
    (logs / "2026-12-21").mkdir(parents=True)
    (logs / "2026-12-21" / "12_00_00.ulg").write_bytes(bytes(range(256)) * 400)  # 102 400 B
    (tmp_path / "secret.txt").write_text("host file")
    tree = Tree()
    tree.add_file("/etc/extras/parameters.json", b'{"version": 1}')
    tree.add_file("etc/extras/component_general.json", lambda: b"x" * 10)
    tree.mount("/log", logs)
    clock = Clock()
    s = FtpServer(tree, clock)
    s.clock_ = clock
    return s


def req(op: int, seq: int = 0, *, path: str = "", data: bytes | None = None, **kw) -> bytes:
    d = path.encode() if data is None else data
    return Payload(seq=seq, opcode=op, size=kw.pop("size", len(d)), data=d, **kw).pack()


def one(server: FtpServer, raw: bytes, who=WHO) -> Payload:
    replies = server.handle(who, raw)
    assert len(replies) == 1
    assert all(len(r) == ftp.PAYLOAD_LEN for r in replies)
    return Payload.parse(replies[0])


def nak_code(p: Payload) -> int:
    assert p.opcode == ftp.NAK, p
    return p.data[0]


def open_ro(server: FtpServer, path: str, seq: int = 0, who=WHO) -> Payload:
    p = one(server, req(ftp.OPEN_RO, seq, path=path), who)
    assert p.opcode == ftp.ACK, p
    return p


def test_header_layout_is_the_spec() -> None:
    # seq u16, session, opcode, size, req_opcode, burst_complete, padding, offset u32
    raw = Payload(seq=0x1234, session=2, opcode=5, size=3, req_opcode=4, burst_complete=1,
                  offset=0xA0B0C0D0, data=b"abc").pack()  # fmt: skip
    assert raw[:12] == bytes([0x34, 0x12, 2, 5, 3, 4, 1, 0, 0xD0, 0xC0, 0xB0, 0xA0])
    assert raw[12:15] == b"abc" and len(raw) == 251 and ftp.MAX_DATA == 239


def test_open_read_terminate(server) -> None:
    p = open_ro(server, "/etc/extras/parameters.json", seq=7)
    assert p.seq == 8 and p.req_opcode == ftp.OPEN_RO and p.size == 4
    (size,) = struct.unpack("<I", p.data[:4])
    assert size == 14
    r = one(server, req(ftp.READ, 8, session=p.session, size=239, data=b"", offset=0))
    assert r.opcode == ftp.ACK and r.seq == 9 and r.data[: r.size] == b'{"version": 1}'
    r = one(server, req(ftp.READ, 9, session=p.session, size=239, data=b"", offset=14))
    assert nak_code(r) == ftp.ERR_EOF
    r = one(server, req(ftp.TERMINATE, 10, session=p.session))
    assert r.opcode == ftp.ACK
    r = one(server, req(ftp.READ, 11, session=p.session, size=10, data=b""))
    assert nak_code(r) == ftp.ERR_INVALID_SESSION


def test_paths_without_leading_slash_and_callables(server) -> None:
    p = open_ro(server, "etc/extras/component_general.json")
    assert struct.unpack("<I", p.data[:4])[0] == 10


def test_missing_paths_and_escapes_are_file_not_found(server, tmp_path) -> None:
    for path in ("/nope", "/etc/extras/none.json", "@PARAM/param.pck?withdefaults=1",
                 "/log/../secret.txt", "../secret.txt", "/log/2026-12-21/../../secret.txt",
                 str(tmp_path / "secret.txt"), "/etc/passwd"):  # fmt: skip
        for op in (ftp.OPEN_RO, ftp.LIST, ftp.CRC32):
            assert nak_code(one(server, req(op, 0, path=path))) == ftp.ERR_NOT_FOUND, (op, path)
    assert not server.sessions


def test_symlink_out_of_a_mount_is_refused(server, tmp_path) -> None:
    os.symlink(tmp_path / "secret.txt", tmp_path / "log" / "link.txt")
    assert nak_code(one(server, req(ftp.OPEN_RO, path="/log/link.txt"))) == ftp.ERR_NOT_FOUND
    names = _list_all(server, "/log")
    assert "link.txt" not in str(names)


def test_open_a_folder_is_eisdir(server) -> None:
    for path in ("/log", "/etc"):
        p = one(server, req(ftp.OPEN_RO, path=path))
        assert nak_code(p) == ftp.ERR_FAIL_ERRNO and p.size == 2 and p.data[1] == errno.EISDIR


def _list_all(server: FtpServer, path: str) -> list[bytes]:
    out, seq = [], 0
    while True:
        p = one(server, req(ftp.LIST, seq, path=path, offset=len(out)))
        seq += 1
        if p.opcode == ftp.NAK:
            assert p.data[0] == ftp.ERR_EOF
            return out
        out += [e for e in p.data[: p.size].split(b"\0") if e]


def test_list_directory(server) -> None:
    assert _list_all(server, "/") == [b"Detc", b"Dlog"]
    assert _list_all(server, "") == [b"Detc", b"Dlog"]
    assert _list_all(server, "/etc/extras") == [
        b"Fcomponent_general.json\t10",
        b"Fparameters.json\t14",
    ]
    assert _list_all(server, "/log/2026-12-21") == [b"F12_00_00.ulg\t102400"]
    assert nak_code(one(server, req(ftp.LIST, path="/etc/extras/parameters.json"))) == 10


def test_list_pages_by_entry_offset(server, tmp_path) -> None:
    d = tmp_path / "log" / "many"
    d.mkdir()
    for i in range(40):
        (d / f"file_with_a_long_name_{i:03d}.ulg").write_bytes(b"x")
    entries = _list_all(server, "/log/many")
    assert len(entries) == 40 and len(set(entries)) == 40  # several pages, none lost or twice


def test_burst_read_whole_file(server) -> None:
    p = open_ro(server, "/log/2026-12-21/12_00_00.ulg")
    assert server.handle(WHO, req(ftp.BURST, 1, session=p.session, size=239, data=b"")) == []
    got = bytearray()
    seqs = []
    done = False
    seq = 2
    while not done:
        packets = list(server.burst(8))
        assert packets, "burst stalled"
        for who, raw in packets:
            assert who == WHO
            b = Payload.parse(raw)
            seqs.append(b.seq)
            assert b.req_opcode == ftp.BURST
            if b.opcode == ftp.NAK:
                assert b.data[0] == ftp.ERR_EOF
                done = True
                break
            assert b.offset == len(got)
            got += b.data[: b.size]
            if b.burst_complete:  # next chunk, as a client does
                seq = b.seq
                server.handle(WHO, req(ftp.BURST, seq, session=p.session, offset=len(got),
                                       size=239, data=b""))  # fmt: skip
    assert bytes(got) == bytes(range(256)) * 400
    assert seqs[0] == 2  # the request's seq + 1, then counting on
    assert list(server.burst(8)) == []


def test_crc32_is_px4s(server) -> None:
    data = bytes(range(256)) * 12 + b"tail"
    server.tree.add_file("/etc/crc.bin", data)
    p = one(server, req(ftp.CRC32, path="/etc/crc.bin"))
    assert p.opcode == ftp.ACK and p.size == 4
    # PX4's crc32part (NuttX): table-driven, reflected, from 0 and no final inversion
    crc = 0
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = (crc >> 1) ^ (0xEDB88320 if crc & 1 else 0)
    assert struct.unpack("<I", p.data[:4])[0] == crc
    assert ftp.crc32_mavlink(b"123456789") != zlib.crc32(b"123456789")
    # in pieces, as the server reads a file
    assert ftp.crc32_mavlink(data[1000:], ftp.crc32_mavlink(data[:1000])) == crc


def test_writes_are_protected_unknown_opcodes_unknown(server) -> None:
    for op in sorted(ftp.WRITE_OPS):
        assert nak_code(one(server, req(op, path="/log/x.ulg"))) == ftp.ERR_PROTECTED, op
    for op in (16, 17, 100, ftp.ACK, ftp.NAK, 255):
        assert nak_code(one(server, req(op))) == ftp.ERR_UNKNOWN_COMMAND, op
    assert one(server, req(ftp.NONE)).opcode == ftp.ACK


def test_invalid_size(server) -> None:
    raw = bytearray(req(ftp.OPEN_RO, path="/etc"))
    raw[4] = 240
    assert nak_code(one(server, bytes(raw))) == ftp.ERR_INVALID_SIZE


def test_sessions_are_per_requester_and_limited(server) -> None:
    path = "/etc/extras/parameters.json"
    mine = [open_ro(server, path, seq=i).session for i in range(ftp.MAX_SESSIONS)]
    assert len(set(mine)) == ftp.MAX_SESSIONS
    p = one(server, req(ftp.OPEN_RO, 10, path=path), OTHER)
    assert nak_code(p) == ftp.ERR_NO_SESSIONS
    # another client cannot read or close my sessions; its reset closes only its own
    r = one(server, req(ftp.READ, 11, session=mine[0], size=10, data=b""), OTHER)
    assert nak_code(r) == ftp.ERR_INVALID_SESSION
    assert one(server, req(ftp.RESET, 12), OTHER).opcode == ftp.ACK
    assert len(server.sessions) == ftp.MAX_SESSIONS
    assert one(server, req(ftp.RESET, 13)).opcode == ftp.ACK
    assert not server.sessions
    # idle sessions expire (PX4: 10 s), freeing room
    for i in range(ftp.MAX_SESSIONS):
        open_ro(server, path, seq=20 + i)
    server.clock_.t += ftp.SESSION_IDLE_S + 1
    assert open_ro(server, path, seq=30, who=OTHER).opcode == ftp.ACK


def test_session_id_is_the_clients_when_free(server) -> None:
    """MAVProxy 1.8.75 picks a session id per operation and routes replies by it (an ACK on
    another id is dropped and its open times out); PX4-style clients send 0 and use what the
    ACK says."""
    path = "/etc/extras/parameters.json"
    a = one(server, req(ftp.OPEN_RO, 1, path=path, session=217))
    assert a.opcode == ftp.ACK and a.session == 217
    b = one(server, req(ftp.OPEN_RO, 2, path=path, session=217))  # in use: another id
    assert b.opcode == ftp.ACK and b.session not in (217,) and b.session in server.sessions
    r = one(server, req(ftp.READ, 3, session=217, size=10, data=b""))
    assert r.opcode == ftp.ACK and r.session == 217


def test_resent_request_gets_the_same_reply_without_running_twice(server) -> None:
    raw = req(ftp.OPEN_RO, 5, path="/etc/extras/parameters.json")
    a = server.handle(WHO, raw)
    b = server.handle(WHO, raw)  # our ACK was lost: the client sends the same again
    assert a == b and len(server.sessions) == 1
    # a new request (new seq) runs
    c = Payload.parse(
        server.handle(WHO, req(ftp.OPEN_RO, 6, path="/etc/extras/parameters.json"))[0]
    )
    assert c.opcode == ftp.ACK and len(server.sessions) == 2
    # ... and after RESEND_S the same bytes are a new request
    server.handle(WHO, req(ftp.RESET, 7))
    server.clock_.t += ftp.RESEND_S + 1
    assert Payload.parse(server.handle(WHO, req(ftp.RESET, 7))[0]).opcode == ftp.ACK


def test_fuzzed_payloads_always_get_one_reply(server) -> None:
    rng = random.Random(20)
    paths = ["/log", "/log/..", "..", "/etc/extras/parameters.json", "/\0/x", "a" * 300, ""]
    for i in range(3000):
        if rng.random() < 0.5:
            raw = rng.randbytes(rng.randrange(0, 252))
        else:
            op = rng.choice([*range(0, 18), 128, 129, 200])
            path = rng.choice(paths).encode()[: ftp.MAX_DATA]
            size = rng.choice([len(path), 0, 239, 240, 255])
            raw = Payload(seq=rng.randrange(65536), session=rng.randrange(256), opcode=op,
                          size=size, offset=rng.randrange(2**32), data=path).pack()  # fmt: skip
        replies = server.handle(WHO, raw)
        op = Payload.parse(raw).opcode
        if op == ftp.BURST and not replies:
            continue  # an accepted burst answers through burst()
        assert len(replies) == 1, (i, raw[:16])
        assert Payload.parse(replies[0]).opcode in (ftp.ACK, ftp.NAK)
        for _ in server.burst(4):
            pass
    assert len(server.sessions) <= ftp.MAX_SESSIONS
