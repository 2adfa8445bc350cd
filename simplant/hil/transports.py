"""Link transports of the plant: UDP and a TCP server (its own), anything else via pymavlink.

A transport has `fd` (pollable, or None; it may change, e.g. on a new TCP client), `listen`,
`stream` (bytes, not datagrams: frames may split across reads), `reliable` (TCP: nothing is
lost, so a step is never re-sent; UDP and serial lines may lose bytes),
`peer` (None: nobody to talk to yet / any more), `local_address`, `recv() -> bytes | None`
(non-blocking), `accept_peer(silent_s)`, `send(buf)` and `close()`. Stream transports also
count `connections` (clients accepted so far) so the server sees a new peer.
"""

from __future__ import annotations

import contextlib
import socket
import time
from typing import Any

DRAIN_MAX = 64  # datagrams read per wake-up before deadlines and stop() are checked again
SEND_BACKLOG_MAX = 1 << 20  # bytes queued for a TCP client that does not read; beyond: dropped


def _host_port(url: str) -> tuple[str, str, int]:
    scheme, _, rest = url.partition(":")
    host, _, port = rest.rpartition(":")
    if not host or not port.isdigit():
        raise ValueError(f"link {url!r}: expected {scheme}:HOST:PORT")
    return scheme, host, int(port)


class UdpTransport:
    """`udpin:HOST:PORT` (bind, answer whoever spoke last) or `udpout:HOST:PORT` (send there).

    The peer address is learnt only from datagrams that held a valid MAVLink frame, so random
    bytes from elsewhere cannot redirect the stream.
    """

    stream = False
    reliable = False

    def __init__(self, url: str) -> None:
        scheme, host, port = _host_port(url)
        addr = (host, port)
        self.listen = scheme in ("udpin", "udp")
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        if self.listen:
            self.sock.bind(addr)
            self.peer: tuple[str, int] | None = None
        else:
            self.sock.bind(("127.0.0.1" if host.startswith("127.") else "0.0.0.0", 0))
            self.peer = (socket.gethostbyname(host), addr[1])
        self.sock.setblocking(False)
        self.fd = self.sock.fileno()
        self._last_from: Any = None
        self._peer_heard = 0.0

    @property
    def local_address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def recv(self) -> bytes | None:
        try:
            data, self._last_from = self.sock.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            return None
        except OSError:  # ICMP port unreachable from an earlier send, and the like
            return None
        return data

    def accept_peer(self, silent_s: float = 0.5) -> tuple[bool, bool]:
        """The last datagram was valid MAVLink from `_last_from`: (use it, peer changed).

        It is used if it comes from the peer, or if there is no peer yet, or if the peer has
        been silent for `silent_s` (it died; this is its restarted successor, which takes the
        link over). Anything else (a stray HEARTBEAT, a second autopilot, a forged
        HIL_ACTUATOR_CONTROLS) is ignored: it can neither take the link nor drive the vehicle.
        """
        now = time.monotonic()
        if not self.listen or self._last_from == self.peer:
            self._peer_heard = now
            return True, False
        if self.peer is None or now - self._peer_heard > silent_s:
            changed = self.peer is not None
            self.peer, self._peer_heard = self._last_from, now
            return True, changed
        return False, False

    def send(self, buf: bytes) -> None:
        if self.peer is not None:
            with contextlib.suppress(OSError):  # no listener yet, buffer full: UDP may drop
                self.sock.sendto(buf, self.peer)

    def close(self) -> None:
        self.sock.close()


class TcpServerTransport:
    """`tcpin:HOST:PORT`: listen and serve one client at a time (PX4's simulator link: PX4 is
    the TCP client of port 4560 + instance).

    Until a client connects `peer` is None and `fd` is the listening socket (readable when a
    client knocks; `recv()` then accepts it). When the client disconnects `peer` goes back to
    None and the next client is accepted; `connections` counts them. A second client while
    one is served waits in the listen backlog. Sends never block: what the kernel does not
    take is queued and flushed on the next send or `flush()` (`pending` says there is some).
    """

    stream = True
    reliable = True
    listen = True

    def __init__(self, url: str) -> None:
        _, host, port = _host_port(url)
        self.lsock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.lsock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.lsock.bind((host, port))
        self.lsock.listen(1)
        self.lsock.setblocking(False)
        self.conn: socket.socket | None = None
        self.peer: tuple[str, int] | None = None
        self.fd = self.lsock.fileno()
        self.connections = 0
        self.disconnects = 0
        self.dropped_bytes = 0
        self._out = bytearray()

    @property
    def local_address(self) -> tuple[str, int]:
        return self.lsock.getsockname()

    @property
    def pending(self) -> bool:
        return bool(self._out)

    def _accept(self) -> None:
        try:
            conn, addr = self.lsock.accept()
        except (BlockingIOError, InterruptedError, OSError):
            return
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.conn, self.peer, self.fd = conn, addr, conn.fileno()
        self.connections += 1
        self._out.clear()

    def _drop(self) -> None:
        if self.conn is not None:
            with contextlib.suppress(OSError):
                self.conn.close()
        self.conn, self.peer, self.fd = None, None, self.lsock.fileno()
        self.disconnects += 1
        self._out.clear()

    def recv(self) -> bytes | None:
        if self.conn is None:
            self._accept()
            return None
        try:
            data = self.conn.recv(65536)
        except (BlockingIOError, InterruptedError):
            return None
        except OSError:  # reset by the peer
            self._drop()
            return None
        if not data:  # orderly shutdown by the peer
            self._drop()
            return None
        return data

    def accept_peer(self, silent_s: float = 0.5) -> tuple[bool, bool]:
        return True, False  # one client at a time: whatever arrives is from it

    def flush(self) -> None:
        if self.conn is None or not self._out:
            return
        try:
            n = self.conn.send(self._out)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._drop()
            return
        del self._out[:n]

    def send(self, buf: bytes) -> None:
        if self.conn is None:
            return
        if len(self._out) + len(buf) > SEND_BACKLOG_MAX:  # whole frames only, never a part
            self.dropped_bytes += len(buf)
            return
        self._out += buf
        self.flush()

    def close(self) -> None:
        if self.conn is not None:
            with contextlib.suppress(OSError):
                self.conn.close()
            self.conn = None
        self.lsock.close()


class MavutilTransport:
    """Any other link (tcp:HOST:PORT, serial:/dev/ttyX:BAUD, see quadsil.linkurl) via
    pymavlink's mavutil: byte streams."""

    stream = True

    def __init__(self, url: str) -> None:
        from pymavlink import mavutil

        from quadsil.linkurl import mavutil_target

        device, kwargs = mavutil_target(url)
        self.conn = mavutil.mavlink_connection(
            device, dialect="common", autoreconnect=True, **kwargs
        )
        self.fd = getattr(self.conn, "fd", None)
        self.listen = False
        self.peer = url
        self.connections = 1
        self.reliable = url.startswith("tcp:")  # serial lines lose bytes (and on open)

    @property
    def local_address(self) -> Any:
        return self.peer

    def recv(self) -> bytes | None:
        try:
            data = self.conn.recv(65535)
        except Exception:
            return None
        return bytes(data) if data else None

    def accept_peer(self, silent_s: float = 0.5) -> tuple[bool, bool]:
        return True, False

    def send(self, buf: bytes) -> None:
        with contextlib.suppress(Exception):
            self.conn.write(buf)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.conn.close()


Transport = UdpTransport | TcpServerTransport | MavutilTransport


def open_transport(url: str) -> Transport:
    scheme = url.partition(":")[0]
    if scheme in ("udpin", "udpout", "udp"):
        return UdpTransport(url)
    if scheme == "tcpin":
        return TcpServerTransport(url)
    return MavutilTransport(url)
