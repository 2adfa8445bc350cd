"""The GCS/plant UDP endpoint: frame splitting, message filtering, several clients."""

from __future__ import annotations

import socket
import time

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.mavlink.udp_server import UdpServerLink, split_frames


def _frames() -> list[bytes]:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=25)
    gps = (1, 3, 473977420, 85455940, 488000, 10, 10, 0, 0, 0, 0, 0, 10)
    return [
        mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(mav),
        mavlink2.MAVLink_hil_gps_message(*gps).pack(mav),
        mavlink2.MAVLink_system_time_message(5, 6).pack(mav),
    ]


def test_split_frames_finds_every_frame_and_its_id() -> None:
    fs = _frames()
    got = split_frames(b"".join(fs))
    assert got is not None
    assert [mid for mid, _ in got] == [0, 113, 2]
    assert [f for _, f in got] == fs


def test_split_frames_gives_up_on_anything_that_is_not_whole_frames() -> None:
    fs = _frames()
    assert split_frames(b"".join(fs)[:-3]) is None  # truncated
    assert split_frames(b"\x00garbage" + fs[0]) is None


def test_unwanted_frames_are_skipped_but_the_latest_is_kept() -> None:
    link = UdpServerLink("udpin:127.0.0.1:0", 1, 1, "t")
    link.wanted = {0}
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        tx.sendto(b"".join(_frames()), link.local)
        deadline = time.monotonic() + 2
        msgs: list = []
        while not msgs and time.monotonic() < deadline:
            msgs = link.recv_all()
        assert [m.get_type() for m in msgs] == ["HEARTBEAT"]
        gps = link.decode_latest(113)
        assert gps is not None and gps.lat == 473977420
        assert link.decode_latest(113) is None  # taken
        assert link.bad_packets == 0
    finally:
        tx.close()
        link.close()


def test_every_recent_client_gets_the_traffic() -> None:
    link = UdpServerLink("udpin:127.0.0.1:0", 1, 1, "t")
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for s in (a, b):
            s.bind(("127.0.0.1", 0))
            s.settimeout(2)
            s.sendto(_frames()[0], link.local)
        deadline = time.monotonic() + 2
        while len(link.clients) < 2 and time.monotonic() < deadline:
            link.recv_all()
        link.mav.statustext_send(6, b"hello")
        for s in (a, b):
            data, _ = s.recvfrom(1024)
            msg = mavlink2.MAVLink(None).parse_buffer(data)[0]
            assert msg.get_type() == "STATUSTEXT" and msg.text == "hello"
    finally:
        a.close()
        b.close()
        link.close()


def test_clients_expire_after_their_timeout_and_the_remote_stays() -> None:
    # The client table's bound: a client is served for client_timeout_s after its last valid
    # frame, then dropped (a restarted ground station's old port, a spoofed source).
    link = UdpServerLink("udpout:127.0.0.1:9", 1, 1, "t", client_timeout_s=1.0)
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(10)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
            s.sendto(_frames()[0], link.local)
        deadline = time.monotonic() + 2
        while len(link.clients) < len(socks) and time.monotonic() < deadline:
            link.recv_all()
        assert len(link.targets()) == 1 + len(socks)  # the remote and every client
        socks[0].sendto(_frames()[0], link.local)  # one client stays alive
        time.sleep(0.6)
        link.recv_all()
        time.sleep(0.6)
        t = link.targets()
        assert t == [("127.0.0.1", 9), socks[0].getsockname()], t
        assert len(link.clients) == 1
    finally:
        for s in socks:
            s.close()
        link.close()


def test_a_command_ack_goes_to_the_sender_only() -> None:
    from autopilot.mavlink.gcs import GcsEndpoint

    link = UdpServerLink("udpin:127.0.0.1:0", 1, 1, "t")
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        gcs = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        cmd = mavlink2.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(gcs)
        for s in (a, b):
            s.bind(("127.0.0.1", 0))
            s.settimeout(0.5)
        b.sendto(_frames()[0], link.local)  # b is a known client too
        a.sendto(cmd, link.local)
        deadline = time.monotonic() + 2
        msgs: list = []
        while len(link.clients) < 2 and time.monotonic() < deadline:
            msgs += link.recv_all()
        command = next(m for m in msgs if m.get_type() == "COMMAND_LONG")
        ep = GcsEndpoint(link)
        ep.ack(command, 400, 0)
        ep.statustext(6, "for everyone")

        def kinds(s: socket.socket) -> list[str]:
            rx, out = mavlink2.MAVLink(None), []
            try:
                while True:
                    data, _ = s.recvfrom(2048)
                    out += [m.get_type() for m in rx.parse_buffer(data) or []]
            except TimeoutError:
                return out

        assert kinds(a) == ["COMMAND_ACK", "STATUSTEXT"]
        assert kinds(b) == ["STATUSTEXT"]
    finally:
        a.close()
        b.close()
        link.close()


def test_autopilot_bind_defaults_follow_the_remote() -> None:
    # A loopback socket cannot send to another host: binds follow the remote's address.
    from autopilot import cli

    a = cli.parse_args(["--gcs", "udpout:10.0.0.3:14550", "--instance", "2"])
    assert (a.gcs_bind, a.api_bind) == ("0.0.0.0:18572", "127.0.0.1:14582")
    a = cli.parse_args([])
    assert (a.gcs_bind, a.api_bind) == ("127.0.0.1:18570", "127.0.0.1:14580")
    a = cli.parse_args(["--api", "udpout:192.168.1.5:14540", "--gcs-bind", "10.0.0.2:1"])
    assert (a.gcs_bind, a.api_bind) == ("10.0.0.2:1", "0.0.0.0:14580")
