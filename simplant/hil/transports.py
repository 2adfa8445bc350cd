"""Link transports of the plant: UDP (its own, fast) and anything else pymavlink opens.

A transport has `fd` (pollable, or None), `listen`, `peer`, `local_address`, `recv() -> bytes |
None` (non-blocking), `accept_peer(silent_s)`, `send(buf)` and `close()`.
"""

from __future__ import annotations

import contextlib
import socket
import time
from typing import Any

DRAIN_MAX = 64  # datagrams read per wake-up before deadlines and stop() are checked again


class UdpTransport:
    """`udpin:HOST:PORT` (bind, answer whoever spoke last) or `udpout:HOST:PORT` (send there).

    The peer address is learnt only from datagrams that held a valid MAVLink frame, so random
    bytes from elsewhere cannot redirect the stream.
    """

    def __init__(self, url: str) -> None:
        scheme, _, rest = url.partition(":")
        host, _, port = rest.rpartition(":")
        if not host or not port.isdigit():
            raise ValueError(f"link {url!r}: expected {scheme}:HOST:PORT")
        addr = (host, int(port))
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


class MavutilTransport:
    """Any other pymavlink connection string (tcp:, tcpin:, serial ...), via mavutil."""

    def __init__(self, url: str) -> None:
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection(url, dialect="common", autoreconnect=True)
        self.fd = getattr(self.conn, "fd", None)
        self.listen = False
        self.peer = url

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


def open_transport(url: str) -> UdpTransport | MavutilTransport:
    scheme = url.partition(":")[0]
    if scheme in ("udpin", "udpout", "udp"):
        return UdpTransport(url)
    return MavutilTransport(url)
