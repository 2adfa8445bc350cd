"""Link strings every program takes, beyond pymavlink's own: the one place they are read.

    udpin:HOST:PORT  udpout:HOST:PORT    datagrams (pymavlink's, and the plant's own UDP)
    tcpin:HOST:PORT                      a TCP server (simplant's own: one client at a time;
                                         the autopilot's GCS/API links: up to 4)
    tcp:HOST:PORT                        a TCP client (pymavlink, or the autopilot's GCS
                                         link's own; reconnects)
    serial:/dev/ttyX:BAUD                a serial port (pyserial), BAUD default 57600
    /dev/ttyX  (with baud= elsewhere)    pymavlink's own spelling, passed through

`mavutil_target(url)` gives what `pymavlink.mavutil.mavlink_connection` needs for it.
"""

from __future__ import annotations

from typing import Any

DEFAULT_BAUD = 57600  # a telemetry radio's; plant links over serial want 921600


def mavutil_target(url: str) -> tuple[str, dict[str, Any]]:
    """url -> (device or pymavlink string, keyword arguments). ValueError for a bad serial
    spelling (names the string and the expected form)."""
    if not url.startswith("serial:"):
        return url, {}
    rest = url[len("serial:") :]
    dev, sep, baud = rest.rpartition(":")
    if not sep:
        dev, baud = rest, str(DEFAULT_BAUD)
    if not dev or not baud.isdigit() or int(baud) <= 0:
        raise ValueError(f"link {url!r}: expected serial:/dev/ttyX:BAUD")
    return dev, {"baud": int(baud)}


def is_stream(url: str) -> bool:
    """True for links that carry bytes, not datagrams (frames may split across reads)."""
    return not url.startswith(("udpin:", "udpout:", "udp:", "udpbcast:"))
