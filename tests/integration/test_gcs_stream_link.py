"""autopilot/mavlink/stream_link.py in-process: the GCS link over TCP (server and client) and
a serial port (a pty), with real sockets and terminals, no other process.

Frames split at every byte parse; one client's garbage does not cost another its frames;
`only()` answers one client; a fifth client is refused; the TCP client connects when its
server comes up and again after it went away; the serial port never sends faster than its
line (57600 baud: 5 760 B/s) and counts what overflows; signing covers every peer.
"""

from __future__ import annotations

import os
import select
import socket
import time
import tty

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import common as mavlink2

from autopilot.mavlink import stream_link
from autopilot.mavlink.gcs import GcsEndpoint
from autopilot.mavlink.stream_link import StreamLink
from quadsil import signing
from tests.conftest import free_tcp_port

pytestmark = pytest.mark.timeout(60)


def _client_mav() -> mavlink2.MAVLink:
    m = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    m.robust_parsing = True
    return m


def _frames(m: mavlink2.MAVLink) -> bytes:
    return (
        m.heartbeat_encode(6, 8, 0, 0, 4).pack(m)
        + m.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(m)
        + m.param_request_read_encode(1, 1, b"MPC_XY_VEL_MAX", -1).pack(m)
    )


def _pump(link: StreamLink, until, timeout: float = 5.0) -> list:
    got: list = []
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        select.select([link.fileno()], [], [], 0.02)
        got += link.recv_all()
        if until(got):
            return got
    raise TimeoutError(f"got {[m.get_type() for m in got]}")


def _recv_all(sock: socket.socket, parser: mavlink2.MAVLink, seconds: float) -> list:
    sock.settimeout(0.05)
    out: list = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            data = sock.recv(65536)
        except TimeoutError:
            continue
        if not data:
            break
        out += [m for m in parser.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]
    return out


@pytest.fixture
def server():
    port = free_tcp_port()
    link = StreamLink(f"tcpin:127.0.0.1:{port}", 1, 1, "gcs")
    yield link, port
    link.close()


def test_frames_split_at_every_byte_parse_per_client(server) -> None:
    link, port = server
    a = socket.create_connection(("127.0.0.1", port))
    b = socket.create_connection(("127.0.0.1", port))
    try:
        _pump(link, lambda _g: len(link.peers) == 2)
        data_a, data_b = _frames(_client_mav()), _frames(_client_mav())
        # a: one byte per write; b, meanwhile: noise, its frames, then half a frame that never
        # ends (with one parser for both, that half would swallow a's next bytes)
        got: list = []
        for i in range(len(data_a)):
            a.sendall(data_a[i : i + 1])
            if i == len(data_a) // 2:
                b.sendall(b"noise" + data_b + data_b[:15])
            got += _pump(link, lambda _g: True, 0.05) if i % 16 == 0 else link.recv_all()
        have = len(got)
        got += _pump(link, lambda g: have + len(g) >= 6) if have < 6 else []
        by_peer: dict = {}
        for m in got:
            by_peer.setdefault(m._quadsil_addr, []).append(m.get_type())
        want = ("HEARTBEAT", "COMMAND_LONG", "PARAM_REQUEST_READ")
        assert [tuple(v) for v in by_peer.values()] == [want, want], by_peer
        assert link.connections == 2
    finally:
        a.close()
        b.close()


def test_only_answers_one_client_and_streams_go_to_all(server) -> None:
    link, port = server
    a, b = (socket.create_connection(("127.0.0.1", port)) for _ in range(2))
    try:
        a.sendall(_frames(_client_mav()))
        got = _pump(link, lambda g: any(m.get_type() == "COMMAND_LONG" for m in g))
        cmd = next(m for m in got if m.get_type() == "COMMAND_LONG")
        ep = GcsEndpoint(link)
        ep.ack(cmd, 400, 0)  # to a alone
        link.mav.heartbeat_send(2, 12, 0, 0, 3)  # to both
        ra, rb = _recv_all(a, _client_mav(), 0.3), _recv_all(b, _client_mav(), 0.3)
        assert [m.get_type() for m in ra] == ["COMMAND_ACK", "HEARTBEAT"]
        assert [m.get_type() for m in rb] == ["HEARTBEAT"]
    finally:
        a.close()
        b.close()


def test_a_client_beyond_the_limit_is_refused_and_a_closed_one_dropped(server) -> None:
    link, port = server
    n = stream_link.MAX_CLIENTS + 1
    socks = [socket.create_connection(("127.0.0.1", port)) for _ in range(n)]
    try:
        _pump(link, lambda _g: link.refused == 1)
        assert len(link.peers) == stream_link.MAX_CLIENTS
        socks[0].close()
        _pump(link, lambda _g: link.disconnects == 1)
        assert len(link.peers) == stream_link.MAX_CLIENTS - 1
    finally:
        for s in socks:
            s.close()


def test_the_tcp_client_connects_when_the_server_comes_and_again_after_it_left() -> None:
    port = free_tcp_port()
    link = StreamLink(f"tcp:127.0.0.1:{port}", 1, 1, "gcs")
    lsock = None
    try:
        link.flush()  # nobody listens yet: no peer, no error
        assert not link.peers
        lsock = socket.create_server(("127.0.0.1", port))
        lsock.settimeout(5)
        for round_ in range(2):
            deadline = time.monotonic() + 5
            conn = None
            while conn is None and time.monotonic() < deadline:
                link.flush()
                link.recv_all()
                r, _, _ = select.select([lsock], [], [], 0.05)
                if r:
                    conn, _ = lsock.accept()
            assert conn is not None, f"round {round_}: no connection"
            _pump(link, lambda _g: bool(link.peers))
            link.mav.heartbeat_send(2, 12, 0, 0, 3)
            assert [m.get_type() for m in _recv_all(conn, _client_mav(), 0.3)] == ["HEARTBEAT"]
            conn.close()  # the server drops us: the link reconnects after RECONNECT_S
            _pump(link, lambda _g: not link.peers)
        assert link.connections == 2 and link.disconnects == 2
    finally:
        link.close()
        if lsock is not None:
            lsock.close()


@pytest.fixture
def pty_link():
    master, slave = os.openpty()
    tty.setraw(slave)
    link = StreamLink(f"serial:{os.ttyname(slave)}:57600", 1, 1, "gcs")
    yield link, master
    link.close()
    os.close(master)
    os.close(slave)


def test_a_serial_port_sends_at_most_its_lines_rate_and_counts_the_overflow(pty_link) -> None:
    link, master = pty_link
    line = 57600 / 10
    got, t0 = 0, time.monotonic()
    while time.monotonic() - t0 < 1.0:  # offer ~4x the line
        for _ in range(6):
            link.mav.attitude_send(0, 0.1, 0.2, 0.3, 0, 0, 0)
        assert link.tx_room() <= line * stream_link.SERIAL_WINDOW_S
        link.flush()
        r, _, _ = select.select([master], [], [], 0.004)
        if r:
            got += len(os.read(master, 65536))
    elapsed = time.monotonic() - t0
    # the pacing's only slack: one burst (SERIAL_BURST_S of line) at the start
    assert got <= line * (elapsed + stream_link.SERIAL_BURST_S) + 1, (got, elapsed)
    assert got >= 0.7 * line * elapsed, (got, elapsed)  # and it does use the line
    assert link.dropped_frames > 0 and link.queued() <= line * stream_link.SERIAL_QUEUE_S
    assert link.tx_room() == 0


def test_a_serial_port_reads_split_frames(pty_link) -> None:
    link, master = pty_link
    data = _frames(_client_mav())
    for i in range(0, len(data), 7):
        os.write(master, data[i : i + 7])
        time.sleep(0.001)
    got = _pump(link, lambda g: len(g) >= 3)
    assert [m.get_type() for m in got] == ["HEARTBEAT", "COMMAND_LONG", "PARAM_REQUEST_READ"]
    assert {m._quadsil_addr for m in got} == {next(iter(link.peers.values())).key}


def test_signing_covers_every_peer(server) -> None:
    link, port = server
    key = bytes(range(32))
    signing.apply(link.mav, key)
    signed, unsigned = _client_mav(), _client_mav()
    signing.apply(signed, key)
    a, b = (socket.create_connection(("127.0.0.1", port)) for _ in range(2))
    try:
        a.sendall(signed.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(signed))
        b.sendall(unsigned.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(unsigned))
        got = _pump(link, lambda g: len(g) >= 1 and link.bad_packets >= 1)
        assert [m.get_type() for m in got] == ["COMMAND_LONG"]
        assert got[0]._quadsil_addr == a.getsockname()
    finally:
        a.close()
        b.close()


def test_a_missing_serial_device_or_a_taken_port_is_a_clear_error() -> None:
    with pytest.raises(OSError, match="cannot open /dev/ttyNOPE"):
        StreamLink("serial:/dev/ttyNOPE:57600", 1, 1, "gcs")
    port = free_tcp_port()
    first = StreamLink(f"tcpin:127.0.0.1:{port}", 1, 1, "gcs")
    try:
        with pytest.raises(OSError, match=f"cannot listen on 127.0.0.1:{port}"):
            StreamLink(f"tcpin:127.0.0.1:{port}", 1, 1, "api")
    finally:
        first.close()
    with pytest.raises(ValueError, match="expected tcpin:HOST:PORT"):
        StreamLink("tcpin:nowhere", 1, 1, "gcs")


def test_bulk_senders_wait_for_the_line_on_a_serial_link(pty_link) -> None:
    """An FTP burst read (MAVProxy's parameter download, @PARAM/param.pck) and the
    parameter list go out no faster than the 57600-baud line: the link's queue never holds
    more than the next 0.1 s of line plus one frame, and nothing is dropped."""
    from types import SimpleNamespace

    from autopilot.control.params import load_params as load_control
    from autopilot.mavlink.ftp_service import FtpService
    from autopilot.mavlink.params_server import ParamServer, ParamStore
    from autopilot.params import load_params
    from quadsil import ftp_wire

    link, master = pty_link
    ep = GcsEndpoint(link)
    store = ParamStore(load_params(None), load_control())
    ftp, params = FtpService(1, params=store), ParamServer(store)
    who = next(iter(link.peers.values())).key

    def ftp_msg(op: int, **kw):
        raw = ftp_wire.Payload(opcode=op, **kw).pack()
        return SimpleNamespace(
            get_type=lambda: "FILE_TRANSFER_PROTOCOL", target_system=1, target_component=1,
            get_srcSystem=lambda: 255, get_srcComponent=lambda: 190, payload=raw,
            _quadsil_addr=who,
        )  # fmt: skip

    name = b"@PARAM/param.pck"
    ftp.handle(ep, ftp_msg(ftp_wire.OPEN_RO, size=len(name), data=name))
    ftp.handle(ep, ftp_msg(ftp_wire.BURST, seq=1, session=0, size=ftp_wire.MAX_DATA))
    params.handle(
        SimpleNamespace(get_type=lambda: "PARAM_REQUEST_LIST", target_system=1,
                        target_component=1), ep)  # fmt: skip
    frame = 12 + 254 + 13
    worst, got, t0 = 0, 0, time.monotonic()
    while time.monotonic() - t0 < 1.5:
        now = time.monotonic()
        ftp.tick(now)
        params.tick(now)
        link.flush()
        worst = max(worst, link.queued())
        r, _, _ = select.select([master], [], [], 0.005)
        if r:
            got += len(os.read(master, 65536))
    window = 57600 / 10 * stream_link.SERIAL_WINDOW_S
    assert worst <= window + frame, worst
    assert link.dropped_frames == 0
    assert got > 5000  # and the line was kept busy: ~1.5 s x 5 760 B/s
