"""A thin, non-blocking wrapper around one pymavlink connection.

Malformed input (bad CRC, truncated frames, random bytes) never raises out of here: pymavlink's
robust parser turns it into BAD_DATA, which we count and drop.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

import contextlib

from pymavlink import mavutil

from quadsil.linkurl import mavutil_target


class Link:
    """One MAVLink endpoint given as a pymavlink connection string (udpout:host:port, ...)."""

    def __init__(self, url: str, sysid: int, compid: int, name: str) -> None:
        self.url, self.name = url, name
        device, kwargs = mavutil_target(url)  # serial:/dev/ttyX:BAUD too
        self.conn = mavutil.mavlink_connection(
            device, source_system=sysid, source_component=compid, dialect="common",
            autoreconnect=True, **kwargs,
        )  # fmt: skip
        self.conn.mav.robust_parsing = True
        self.mav = self.conn.mav
        self.bad_packets = 0
        self.received = 0
        self.last_rx_wall: float | None = None
        # The same attributes as UdpServerLink's (autopilot.interfaces.PlantLink); pymavlink
        # decodes every message here, so neither filter applies.
        self.wanted: set[int] | None = None
        self.fast: dict | None = None

    def send_fast(self, codec, *wire_values) -> None:
        """A quadsil.hilcodec message from its wire-order values, sent through pymavlink."""
        self.mav.send(codec.cls(*codec.fields_from_wire(wire_values)))

    def decode_latest(self, msgid: int) -> None:
        """Nothing is filtered out here, so nothing is kept to decode later."""
        return None

    def fileno(self) -> int:
        return self.conn.fd

    def recv_all(self, limit: int = 256) -> list:
        """Every complete message waiting now (at most `limit`), malformed ones counted."""
        out = []
        for _ in range(limit):
            try:
                msg = self.conn.recv_msg()
            except (
                OSError,
                ValueError,
                IndexError,
                TypeError,
                KeyError,
                OverflowError,
                AttributeError,
            ):
                # pymavlink can still raise on some corrupt MAVLink 2 frames; drop the buffer.
                self.bad_packets += 1
                self._flush_parser()
                continue
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                self.bad_packets += 1
                continue
            self.received += 1
            out.append(msg)
        return out

    def _flush_parser(self) -> None:
        try:
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
        except AttributeError:
            pass

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.conn.close()
