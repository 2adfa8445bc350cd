"""A MAVLink UDP endpoint that serves several ground stations at once, the way PX4 SITL does.

It binds a known local port (PX4 SITL: 18570 for the GCS link, 14580 for the API link) and
sends everything to a configured remote (14550 / 14540) *and* to every client that has sent it
anything in the last `client_timeout_s` seconds. So one `gs record` can hold 14550 while other
`gs` commands talk to 18570, with no router in between.
"""

from __future__ import annotations

import contextlib
import os
import socket
import sys
import time
from collections.abc import Iterator

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink2

from quadsil.hilcodec import MessageCodec, decode_fast, split_frames

__all__ = ["UdpServerLink", "parse_udp_url", "split_frames"]

Addr = tuple[str, int]


def parse_udp_url(url: str) -> tuple[str, Addr]:
    """'udpout:H:P' (send to H:P) or 'udpin:H:P' (bind H:P, answer clients) -> (kind, addr)."""
    try:
        kind, host, port = url.split(":")
        if kind not in ("udpout", "udpin", "udp"):
            raise ValueError
        return ("udpin" if kind == "udp" else kind), (host, int(port))
    except ValueError:
        raise ValueError(f"{url!r} is not a UDP link like udpout:127.0.0.1:14550") from None


class _Fanout:
    """File-like object pymavlink writes packed messages into."""

    def __init__(self, sock: socket.socket, link: UdpServerLink) -> None:
        self.sock, self.link = sock, link

    def write(self, data: bytes) -> None:
        for addr in self.link.targets():
            try:
                self.sock.sendto(data, addr)
            except OSError:
                self.link.send_errors += 1  # nobody listening (ICMP refused) is normal for UDP


class UdpServerLink:
    """Same surface as `Link` (fileno, recv_all, mav, close, counters)."""

    def __init__(
        self,
        url: str,
        sysid: int,
        compid: int,
        name: str,
        bind: Addr | None = None,
        client_timeout_s: float = 10.0,
    ) -> None:
        kind, addr = parse_udp_url(url)
        self.url, self.name = url, name
        # Resolve a host name once: a lookup per send would sit in the control loop, and a
        # client known by name and by address would get everything twice.
        try:
            addr = (socket.gethostbyname(addr[0]), addr[1])
        except OSError as e:
            raise OSError(f"{name} link: cannot resolve {addr[0]!r}: {e}") from None
        self.remote: Addr | None = addr if kind == "udpout" else None
        # Send from loopback to a loopback peer (the default), from any address to others.
        any_host = "127.0.0.1" if addr[0].startswith("127.") else "0.0.0.0"
        local = addr if kind == "udpin" else (bind or (any_host, 0))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(local)
        except OSError as e:
            if kind == "udpin" or local[1] == 0:
                self.sock.close()
                raise OSError(
                    f"{name} link: cannot bind {local[0]}:{local[1]}: {e.strerror}"
                ) from None
            # The well-known local port (PX4 SITL's) is taken, e.g. by another autopilot:
            # still send to the remote, from any port, and say so.
            self.sock.bind((local[0], 0))
            print(
                f"autopilot: {name} link: {local[0]}:{local[1]} is in use; "
                f"bound {self.sock.getsockname()[1]} instead",
                file=sys.stderr,
            )
        self.sock.setblocking(False)
        self.local = self.sock.getsockname()
        self.client_timeout_s = client_timeout_s
        self.clients: dict[Addr, float] = {}
        self.mav = mavlink2.MAVLink(_Fanout(self.sock, self), srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.bad_packets = 0
        self.received = 0
        self.send_errors = 0
        # Message ids to decode (None: all). The plant link sets it: every step brings four
        # frames and the estimator in use needs only some of them.
        self.wanted: set[int] | None = None
        self._only: Addr | None = None
        self.latest_raw: dict[int, bytes] = {}
        # Message ids decoded by quadsil.hilcodec instead of pymavlink (the plant link sets
        # it: the per-step HIL messages). Unsigned frames only: with signing on, pymavlink.
        self.fast: dict[int, MessageCodec] | None = None
        self.last_rx_wall: float | None = None

    @contextlib.contextmanager
    def only(self, addr: Addr | None) -> Iterator[None]:
        """Within the block, send to `addr` alone (a reply to one client); None: to all."""
        prev, self._only = self._only, addr
        try:
            yield
        finally:
            self._only = prev

    def targets(self) -> list[Addr]:
        if self._only is not None:
            return [self._only]
        now = time.monotonic()
        out = [self.remote] if self.remote is not None else []
        for addr, seen in list(self.clients.items()):
            if now - seen > self.client_timeout_s:
                del self.clients[addr]
            elif addr != self.remote:
                out.append(addr)
        return out

    def fileno(self) -> int:
        return self.sock.fileno()

    def recv_all(self, limit: int = 256) -> list:
        out: list = []
        for _ in range(limit):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                continue  # e.g. ICMP port unreachable from an earlier send
            out.extend(self.parse_datagram(data, addr))
        return out

    def parse_datagram(self, data: bytes, addr: Addr) -> list:
        """The good messages of one datagram from `addr` (each tagged with it, for replies);
        malformed frames counted, never raised."""
        now = time.monotonic()
        msgs = None
        if self.wanted is not None or self.fast is not None:
            frames_ = split_frames(data)
            if frames_ is not None:
                if self.wanted is not None:
                    frames_ = self._keep_wanted(frames_)
                    if not frames_:
                        self.clients[addr] = self.last_rx_wall = now
                        return []
                if self.fast is not None and not self.mav.signing.secret_key:
                    msgs = decode_fast(frames_, self.fast)
                if msgs is None:  # pymavlink gets the kept frames only
                    data = b"".join(f for _, f in frames_)
        if msgs is None:  # anything the fast path does not take: pymavlink decides and counts
            if self.mav.buf_len():
                # A frame never spans UDP datagrams: what an earlier one left (a truncated frame,
                # perhaps another client's) must not swallow this one's frames.
                self.bad_packets += 1
                self._reset_parser()
            try:
                msgs = self.mav.parse_buffer(data) or []
            except Exception:
                self.bad_packets += 1
                self._reset_parser()
                return []
        out = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.bad_packets += 1
                continue
            self.received += 1
            m._quadsil_addr = addr  # who to answer
            out.append(m)
        if out:
            self.clients[addr] = now
            self.last_rx_wall = now
        return out

    def send_fast(self, codec: MessageCodec, *wire_values) -> None:
        """Send one message packed by quadsil.hilcodec (wire-order values), with this link's
        sequence number and ids, as pymavlink's `<msg>_send` would; signed links use pymavlink."""
        mav = self.mav
        if mav.signing.sign_outgoing:
            mav.send(codec.cls(*codec.fields_from_wire(wire_values)))
            return
        mav.file.write(codec.pack(mav.seq, mav.srcSystem, mav.srcComponent, *wire_values))
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1

    def _keep_wanted(self, frames_: list[tuple[int, bytes]]) -> list[tuple[int, bytes]]:
        """The frames whose message id is wanted, dropping the rest before the (costly)
        decode; the latest raw frame of each dropped id is kept for `decode_latest`."""
        wanted = self.wanted
        keep = []
        for mid, f in frames_:
            if mid in wanted:  # type: ignore[operator]
                keep.append((mid, f))
            else:
                self.latest_raw[mid] = f
        return keep

    def decode_latest(self, msgid: int):
        """The latest frame of a message id that `wanted` filtered out, decoded (or None)."""
        raw = self.latest_raw.pop(msgid, None)
        if raw is None:
            return None
        try:
            msgs = self.mav.parse_buffer(raw) or []
        except Exception:
            self._reset_parser()
            return None
        return next((m for m in msgs if m.get_type() != "BAD_DATA"), None)

    def _reset_parser(self) -> None:
        self.mav.buf = bytearray()
        self.mav.buf_index = 0
        self.mav.expected_length = mavlink2.HEADER_LEN_V1 + 2  # the parser's idle state

    def close(self) -> None:
        self.sock.close()
