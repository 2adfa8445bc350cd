"""Ground-station links over a byte stream: a TCP server (`tcpin:HOST:PORT`), a TCP client
(`tcp:HOST:PORT`) and a serial port (`serial:/dev/ttyX:BAUD`), with the surface of
UdpServerLink (autopilot/mavlink/udp_server.py): `mav`, `fileno`, `recv_all`, `only`, `close`
and its counters, so GcsEndpoint, the router and the services work on either unchanged.

- One pollable `fileno()` for the link's life (an epoll set holding the listening socket,
  every client, the serial port): the loop builds its select list once.
- Each peer has its own parse state: a frame split across reads is completed by the next
  read, and one peer's garbage never swallows another's frames. Messages carry the peer in
  `_quadsil_addr`, so `only(addr)` answers one client (a COMMAND_ACK), as on UDP.
- `tcpin` serves up to MAX_CLIENTS at once (QGroundControl and MAVProxy on one port; ArduPilot
  SITL's 5760 serves one); everything streamed goes to each, and a client connecting later
  gets the streams from then on. `tcp` connects without blocking and again every
  RECONNECT_S while the server is away.
- `serial` sends at most the line's rate, baud/10 bytes/s (8N1), the way a UART drains its
  FIFO: a pseudo-terminal has no baud rate, and what overruns a real radio must overrun here
  too, so a test on a pty measures what a radio would carry.
- Sends never block. Whole frames wait in a per-peer queue up to `queue_max` bytes; a frame
  that does not fit is dropped and counted (`dropped_frames`); a TCP client that falls that
  far behind is disconnected (it does not read; it may reconnect). `tx_room()` says how many
  bytes can still be sent without waiting, so bulk senders (the parameter list) pace
  themselves to the line, as PX4's do with get_free_tx_buf().

Over 400 lines: three transports (TCP server, TCP client, serial) around one core (per-peer
parsing, queues, pacing, one poll set), each too small for a module of its own.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import select
import socket
import time
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.mavlink.udp_server import UdpServerLink
from quadsil.linkurl import mavutil_target

__all__ = ["StreamLink", "is_stream_gcs_url"]

MAX_CLIENTS = 4  # tcpin: more are accepted and closed at once (counted as `refused`)
RECONNECT_S = 1.0  # tcp: between connection attempts
READ_MAX = 65536  # bytes read per peer per recv_all
TCP_QUEUE_MAX = 1 << 20  # bytes queued for a TCP client beyond what its socket took
SERIAL_QUEUE_S = 2.0  # a serial queue holds this many seconds of the line, then drops
SERIAL_BURST_S = 0.05  # pacing: at most this much of the line's rate goes out at once
SERIAL_WINDOW_S = 0.1  # tx_room on a serial link: what fits in the next 0.1 s of line
BITS_PER_BYTE = 10  # 8N1: start bit, 8 data bits, stop bit

Addr = Any  # (host, port) for TCP peers, the device path for a serial port


def is_stream_gcs_url(url: str) -> bool:
    return url.startswith(("tcpin:", "tcp:", "serial:"))


def _host_port(url: str) -> tuple[str, int]:
    scheme, _, rest = url.partition(":")
    host, _, port = rest.rpartition(":")
    if not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"link {url!r}: expected {scheme}:HOST:PORT")
    return host, int(port)


@dataclass
class _Peer:
    """One connected client (or the serial port): its fd, parse state and send queue."""

    key: Addr
    fd: int
    sock: socket.socket | None  # None: a serial port (os.read/os.write on fd)
    parser: Any  # a pymavlink MAVLink sharing the link's signing state
    out: bytearray = field(default_factory=bytearray)
    line_Bps: float | None = None  # serial: the line's byte rate (pacing), None: TCP
    tokens: float = 0.0
    last_s: float = 0.0


class _Fanout:
    """File-like object the link's pymavlink MAVLink writes packed frames into."""

    def __init__(self, link: StreamLink) -> None:
        self.link = link

    def write(self, data: bytes) -> None:
        self.link.queue_frame(bytes(data))


class StreamLink:
    """A GCS/API link over TCP (server or client) or a serial port; see the module doc."""

    def __init__(self, url: str, sysid: int, compid: int, name: str) -> None:
        self.url, self.name = url, name
        self.kind = url.partition(":")[0]
        if self.kind not in ("tcpin", "tcp", "serial"):
            raise ValueError(f"{name} link {url!r}: not tcpin:, tcp: or serial:")
        self.mav = mavlink2.MAVLink(_Fanout(self), srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.bad_packets = 0
        self.received = 0
        self.send_errors = 0
        self.dropped_frames = 0
        self.connections = 0
        self.disconnects = 0
        self.refused = 0
        self.sent_bytes = 0
        self.last_rx_wall: float | None = None
        self.peers: dict[int, _Peer] = {}  # by fd
        self._only: Addr | None = None
        self._poll = select.epoll()
        self._lsock: socket.socket | None = None
        self._connecting: socket.socket | None = None
        self._next_connect = 0.0
        self._serial: Any = None  # the pyserial port (serial:), kept: closing it closes the fd
        self._serial_resume: float | None = None  # a hung-up port is polled again then
        self.baud: int | None = None
        try:
            self._open()
        except BaseException:
            self.close()
            raise

    # --- opening ------------------------------------------------------------------------
    def _open(self) -> None:
        if self.kind == "tcpin":
            host, port = _host_port(self.url)
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind((host, port))
            except OSError as e:
                s.close()
                why = f"{self.name} link: cannot listen on {host}:{port}: {e.strerror}"
                raise OSError(why) from None
            s.listen(MAX_CLIENTS)
            s.setblocking(False)
            self._lsock = s
            self._poll.register(s.fileno(), select.EPOLLIN)
        elif self.kind == "tcp":
            host, port = _host_port(self.url)
            try:
                self.remote = (socket.gethostbyname(host), port)
            except OSError as e:
                raise OSError(f"{self.name} link: cannot resolve {host!r}: {e}") from None
            self._connect(time.monotonic())
        else:
            self._open_serial()

    def _open_serial(self) -> None:
        import serial  # pyserial: the port's termios (raw mode, baud rate)

        device, kwargs = mavutil_target(self.url)
        self.baud = int(kwargs["baud"])
        try:
            port = serial.Serial(device, self.baud, timeout=0, write_timeout=0)
        except (serial.SerialException, OSError, ValueError) as e:
            raise OSError(f"{self.name} link: cannot open {device}: {e}") from None
        self._serial = port
        fd = port.fileno()
        fcntl.fcntl(fd, fcntl.F_SETFL, fcntl.fcntl(fd, fcntl.F_GETFL) | os.O_NONBLOCK)
        now = time.monotonic()
        peer = self._add_peer(device, fd, None)
        peer.line_Bps = self.baud / BITS_PER_BYTE
        peer.last_s = now

    def _add_peer(self, key: Addr, fd: int, sock: socket.socket | None) -> _Peer:
        parser = mavlink2.MAVLink(None)
        parser.robust_parsing = True
        parser.signing = self.mav.signing  # one key, one replay window, one set of counts
        peer = _Peer(key, fd, sock, parser)
        self.peers[fd] = peer
        self._poll.register(fd, select.EPOLLIN)
        self.connections += 1
        return peer

    def _connect(self, now: float) -> None:
        """tcp: start a non-blocking connection (finished in `_connected`)."""
        self._next_connect = now + RECONNECT_S
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setblocking(False)
        rc = s.connect_ex(self.remote)
        if rc not in (0, errno.EINPROGRESS):
            s.close()
            return
        self._connecting = s
        self._poll.register(s.fileno(), select.EPOLLOUT)

    def _connected(self) -> None:
        s, self._connecting = self._connecting, None
        assert s is not None
        self._poll.unregister(s.fileno())
        if s.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR):
            s.close()  # refused: try again after RECONNECT_S
            return
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._add_peer(self.remote, s.fileno(), s)

    def _accept(self) -> None:
        assert self._lsock is not None
        while True:
            try:
                conn, addr = self._lsock.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if len(self.peers) >= MAX_CLIENTS:
                self.refused += 1
                conn.close()
                continue
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._add_peer(addr, conn.fileno(), conn)

    def _drop(self, peer: _Peer) -> None:
        self.peers.pop(peer.fd, None)
        with contextlib.suppress(OSError, ValueError):
            self._poll.unregister(peer.fd)
        if peer.sock is not None:
            with contextlib.suppress(OSError):
                peer.sock.close()
        self.disconnects += 1
        if self.kind == "tcp":
            self._next_connect = time.monotonic() + RECONNECT_S

    # --- receiving ----------------------------------------------------------------------
    def fileno(self) -> int:
        return self._poll.fileno()

    def recv_all(self, limit: int = 256) -> list:
        """Every whole message waiting now from every peer; a new client accepted, a closed
        one dropped; malformed frames counted, never raised."""
        out: list = []
        for fd, ev in self._poll.poll(0):
            if self._lsock is not None and fd == self._lsock.fileno():
                self._accept()
            elif self._connecting is not None and fd == self._connecting.fileno():
                self._connected()
            else:
                peer = self.peers.get(fd)
                if peer is not None:
                    out.extend(self._read(peer, ev))
            if len(out) >= limit:
                break
        self.flush()
        return out

    def _read(self, peer: _Peer, ev: int) -> list:
        try:
            data = peer.sock.recv(READ_MAX) if peer.sock is not None else os.read(peer.fd, READ_MAX)
        except (BlockingIOError, InterruptedError):
            return []
        except OSError:
            if peer.sock is not None:
                self._drop(peer)  # reset by the client
            else:
                self._hung_up(peer)
            return []
        if not data:
            if peer.sock is not None:
                self._drop(peer)  # the client closed
            else:
                self._hung_up(peer)
            return []
        return self._parse(peer, data)

    def _hung_up(self, peer: _Peer) -> None:
        """A serial port that reads EOF or EIO (a pty whose other end closed, an unplugged
        adapter) would wake the loop without end: it leaves the poll set, and is polled
        again every RECONNECT_S (the line may come back)."""
        with contextlib.suppress(OSError, ValueError):
            self._poll.unregister(peer.fd)
        self._serial_resume = time.monotonic() + RECONNECT_S
        peer.out.clear()

    def _parse(self, peer: _Peer, data: bytes) -> list:
        try:
            msgs = peer.parser.parse_buffer(data) or []
        except Exception:  # pymavlink can raise on some corrupt MAVLink 2 frames
            self.bad_packets += 1
            _reset(peer.parser)
            return []
        now = time.monotonic()
        good = []
        for m in msgs:
            if m.get_type() == "BAD_DATA" or isinstance(m, mavlink2.MAVLink_unknown):
                self.bad_packets += 1
                continue
            m._quadsil_addr = peer.key  # who to answer
            good.append(m)
        if good:
            self.received += len(good)
            self.last_rx_wall = now
        return good

    # --- sending ------------------------------------------------------------------------
    # Within the block, send to the peer `addr` alone (a reply to one client): the UDP
    # link's own context manager, on this link's `_only`.
    only = UdpServerLink.only

    def queue_frame(self, frame: bytes) -> None:
        """One packed frame to every peer (or the `only` one): queued whole, then flushed."""
        for peer in list(self.peers.values()):
            if self._only is not None and peer.key != self._only:
                continue
            limit = (
                TCP_QUEUE_MAX if peer.line_Bps is None else peer.line_Bps * SERIAL_QUEUE_S
            )
            if len(peer.out) + len(frame) > limit:
                self.dropped_frames += 1
                if peer.sock is not None:
                    self._drop(peer)  # a client that does not read; it may come back
                continue
            peer.out += frame
            self._flush(peer, time.monotonic())

    def flush(self) -> None:
        """Send what the queues hold and the lines take; connect again if due (tcp). The
        endpoint calls it every pass of the loop's housekeeping."""
        now = time.monotonic()
        idle = self.kind == "tcp" and not self.peers and self._connecting is None
        if idle and now >= self._next_connect:
            self._connect(now)
        if self._serial_resume is not None and now >= self._serial_resume:
            self._serial_resume = None
            for peer in self.peers.values():
                with contextlib.suppress(OSError, ValueError):
                    self._poll.register(peer.fd, select.EPOLLIN)
        for peer in list(self.peers.values()):
            if peer.out:
                self._flush(peer, now)

    def _flush(self, peer: _Peer, now: float) -> None:
        n = len(peer.out)
        if peer.line_Bps is not None:  # the UART's pace
            burst = peer.line_Bps * SERIAL_BURST_S
            peer.tokens = min(burst, peer.tokens + (now - peer.last_s) * peer.line_Bps)
            peer.last_s = now
            n = min(n, int(peer.tokens))
            if n <= 0:
                return
        try:
            if peer.sock is not None:
                sent = peer.sock.send(peer.out[:n])
            else:
                sent = os.write(peer.fd, peer.out[:n])
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self.send_errors += 1
            if peer.sock is not None:
                self._drop(peer)
            else:
                peer.out.clear()  # a port nobody reads (a closed pty): the line loses it
            return
        del peer.out[:sent]
        self.sent_bytes += sent
        if peer.line_Bps is not None:
            peer.tokens -= sent

    def tx_room(self) -> int:
        """Bytes that can be sent to every peer now without waiting in a queue: on a serial
        link what the next SERIAL_WINDOW_S of line carries beyond the queue, on TCP the
        queue's free space; with no peer, any amount (it goes nowhere)."""
        room = []
        for peer in self.peers.values():
            if peer.line_Bps is not None:
                room.append(int(peer.line_Bps * SERIAL_WINDOW_S) - len(peer.out))
            else:
                room.append(TCP_QUEUE_MAX - len(peer.out))
        return max(0, min(room)) if room else TCP_QUEUE_MAX

    def queued(self) -> int:
        return sum(len(p.out) for p in self.peers.values())

    def stats(self) -> dict[str, int]:
        """The link's counters (the autopilot prints them at exit)."""
        return {
            "received": self.received, "bad_packets": self.bad_packets,
            "sent_bytes": self.sent_bytes, "dropped_frames": self.dropped_frames,
            "send_errors": self.send_errors, "connections": self.connections,
            "disconnects": self.disconnects, "refused": self.refused, "queued": self.queued(),
        }  # fmt: skip

    def close(self) -> None:
        for peer in list(self.peers.values()):
            if peer.sock is not None:
                with contextlib.suppress(OSError):
                    peer.sock.close()
        self.peers.clear()
        for s in (self._lsock, self._connecting):
            if s is not None:
                with contextlib.suppress(OSError):
                    s.close()
        if self._serial is not None:
            with contextlib.suppress(Exception):
                self._serial.close()
        with contextlib.suppress(OSError):
            self._poll.close()


def _reset(parser: Any) -> None:
    parser.buf = bytearray()
    parser.buf_index = 0
    parser.expected_length = mavlink2.HEADER_LEN_V1 + 2  # the parser's idle state
