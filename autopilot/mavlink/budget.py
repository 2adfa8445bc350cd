"""The stream budget of one ground-station link: which messages go out at what rate so that
they fit the link's data rate, the way PX4's mavlink module does it
(src/modules/mavlink/mavlink_main.cpp: configure_streams_to_default, update_rate_mult,
update_radio_status).

- Data rate (PX4's `mavlink start -r`, bytes/s): on a serial port by default baud/20, half of
  what the line carries at 8N1 (baud/10); the other half is left for what is not a stream
  (parameter lists, missions, FTP, acknowledgements, status text). A network link (UDP, TCP)
  has none unless one is given (PX4 SITL's links run at -r 4000000: never scaled).
- Base rates: a link with a data rate starts from `RADIO_HZ`, PX4's mode "Normal" (the one it
  runs on a telemetry radio) for the messages quadsil streams; one without keeps the network
  table (streams.STREAMS, PX4's "Onboard"-like rates). SET_MESSAGE_INTERVAL re-times a stream
  on either; on a budgeted link the requested rate is scaled like the others.
- Rate multiplier: mult = (data_rate - constant-rate bytes/s) / scaled bytes/s, at most 1 (no
  flow control: never above the requested rates) and at least 0.05 (something always goes
  out). HEARTBEAT is constant-rate, every other stream is scaled by mult.
- Sizes: each message's largest MAVLink 2 frame (header 10 + whole payload, extensions
  included, + CRC 2, + signature 13 when signing): an upper bound where PX4 uses the average
  size it measured, so the planned streams fit whatever the payloads trim to.
- RADIO_STATUS (sent by a SiK-style radio): its txbuf (% of the radio's buffer free)
  multiplies a radio factor: < 25 % by 0.80, < 35 % by 0.975, > 50 % by 1.025, kept in
  [0.01, 1], forgotten after RADIO_TIMEOUT_S without one (PX4's MAV_RADIO_TOUT). The rate
  multiplier is then min(mult, radio factor), at least 0.05. (PX4 does this only when
  started with `-s`; quadsil always does on a link with a budget.)

Pure functions and one small state (`RadioThrottle`); the endpoint (gcs.py) applies them.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink2

BITS_PER_BYTE = 10  # 8N1
HEADER_CRC_BYTES = 12  # MAVLink 2: 10-byte header, 2-byte CRC
SIGNATURE_BYTES = 13
MULT_MIN = 0.05  # PX4: "so that something is always sent"
RADIO_MULT_MIN = 0.01
RADIO_TIMEOUT_S = 5.0  # PX4's MAV_RADIO_TOUT default
TXBUF_CRITICAL_PCT, TXBUF_LOW_PCT, TXBUF_HALF_PCT = 25, 35, 50  # PX4's RADIO_BUFFER_*

# PX4's mode "Normal" (a telemetry radio) for the streams quadsil has, Hz. Where PX4 does not
# stream a message in that mode it is off here too (0: SET_MESSAGE_INTERVAL turns it on),
# with two exceptions said at the line.
RADIO_HZ: dict[str, float] = {
    "SYS_STATUS": 1.0,
    "EXTENDED_SYS_STATE": 1.0,
    "LOCAL_POSITION_NED": 2.0,  # PX4 1 Hz; gs reads local positions (and waits 1 s for one)
    "ATTITUDE": 15.0,
    "ATTITUDE_QUATERNION": 10.0,
    "GLOBAL_POSITION_INT": 5.0,
    "GPS_RAW_INT": 5.0,
    "HOME_POSITION": 0.5,
    "POSITION_TARGET_LOCAL_NED": 1.5,
    "MISSION_CURRENT": 1.0,  # PX4's mission manager sends it on its own, about this often
    "NAMED_VALUE_FLOAT": 1.0,
    "SYSTEM_TIME": 0.0,
    "VFR_HUD": 4.0,
    "BATTERY_STATUS": 0.5,
    "ALTITUDE": 1.0,
    "ODOMETRY": 0.0,
    "HIGHRES_IMU": 0.0,
    "SCALED_PRESSURE": 1.0,
    "ESTIMATOR_STATUS": 0.5,
    "ACTUATOR_OUTPUT_STATUS": 0.0,
    "HIL_STATE_QUATERNION": 0.0,
}


def line_bytes_per_s(baud: int) -> float:
    """What a serial line carries at 8N1, bytes/s."""
    return baud / BITS_PER_BYTE


def default_data_rate(baud: int) -> int:
    """PX4's default stream data rate on a serial port, bytes/s: half the line."""
    return baud // 20


def frame_bytes(name: str, signed: bool = False) -> int:
    """The largest MAVLink 2 frame of message `name` on the wire, bytes."""
    cls = mavlink2.mavlink_map[getattr(mavlink2, f"MAVLINK_MSG_ID_{name}")]
    return HEADER_CRC_BYTES + cls.unpacker.size + (SIGNATURE_BYTES if signed else 0)


def stream_bytes_per_s(hz: dict[str, float], signed: bool = False) -> float:
    """Bytes/s of the streams at these rates (largest frames)."""
    return sum(frame_bytes(n, signed) * h for n, h in hz.items() if h > 0 and math.isfinite(h))


def multiplier(data_rate: float, hz: dict[str, float], heartbeat_hz: float,
               signed: bool = False, radio_mult: float = 1.0) -> float:  # fmt: skip
    """PX4's rate multiplier for streams at `hz` (plus the constant-rate HEARTBEAT) on a link
    of `data_rate` bytes/s."""
    const = frame_bytes("HEARTBEAT", signed) * max(0.0, heartbeat_hz)
    scaled = stream_bytes_per_s(hz, signed)
    bandwidth = 1.0 if scaled <= 0 else min(1.0, (data_rate - const) / scaled)
    return min(1.0, max(MULT_MIN, min(bandwidth, radio_mult)))


@dataclass
class Plan:
    """What one link sends: the effective rates (Hz), the multiplier and the bytes/s used."""

    hz: dict[str, float]
    mult: float
    bytes_per_s: float  # streams + HEARTBEAT, largest frames


def plan(data_rate: float, requested_hz: dict[str, float], heartbeat_hz: float,
         signed: bool = False, radio_mult: float = 1.0) -> Plan:  # fmt: skip
    m = multiplier(data_rate, requested_hz, heartbeat_hz, signed, radio_mult)
    hz = {n: h * m for n, h in requested_hz.items()}
    used = stream_bytes_per_s(hz, signed) + frame_bytes("HEARTBEAT", signed) * heartbeat_hz
    return Plan(hz, m, used)


@dataclass
class RadioThrottle:
    """The radio factor from RADIO_STATUS.txbuf (PX4's update_radio_status)."""

    mult: float = 1.0
    last_s: float | None = None

    def update(self, txbuf_pct: int, now_s: float) -> None:
        if txbuf_pct < TXBUF_CRITICAL_PCT:
            self.mult *= 0.80  # congestion: down 20 %
        elif txbuf_pct < TXBUF_LOW_PCT:
            self.mult *= 0.975
        elif txbuf_pct > TXBUF_HALF_PCT:
            self.mult *= 1.025  # room to spare: up 2.5 %
        self.mult = min(1.0, max(RADIO_MULT_MIN, self.mult))
        self.last_s = now_s

    def factor(self, now_s: float) -> float:
        """The factor now (1 once the radio has been silent RADIO_TIMEOUT_S)."""
        if self.last_s is not None and now_s - self.last_s > RADIO_TIMEOUT_S:
            self.mult, self.last_s = 1.0, None
        return self.mult


def link_data_rate(url: str, given: float | None) -> float | None:
    """The stream budget of a link, bytes/s: `given` (0: none), else baud/20 on a serial
    port and none (None: unlimited) on a network link."""
    if given is not None:
        return None if given == 0 else float(given)
    if url.startswith("serial:"):
        from quadsil.linkurl import mavutil_target

        return float(default_data_rate(int(mavutil_target(url)[1]["baud"])))
    return None
