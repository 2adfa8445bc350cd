"""One ground-station or API endpoint: identity, streams, acknowledgements, status text.

Streams and heartbeats run on the wall clock (a ground station is a person's screen, whatever
the simulation speed); every time stamp in them is the autopilot clock (simulation time in
lockstep), as PX4 does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.mavlink.link import Link
from autopilot.types import VehicleState
from quadsil import frames, px4modes
from quadsil.px4modes import MAV_MODE_FLAG_CUSTOM_MODE_ENABLED

MAV_TYPE_QUADROTOR = 2
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_AUTO_ENABLED = 4
MAV_STATE_STANDBY = 3
MAV_STATE_ACTIVE = 4
MAV_STATE_CRITICAL = 5

MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4


@dataclass
class Identity:
    armed: bool
    mode: str
    critical: bool = False

    def base_mode(self) -> int:
        b = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.mode.startswith("AUTO") or self.mode == "OFFBOARD":
            b |= MAV_MODE_FLAG_AUTO_ENABLED | MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            b |= MAV_MODE_FLAG_SAFETY_ARMED
        return b

    def system_status(self) -> int:
        if self.critical:
            return MAV_STATE_CRITICAL
        return MAV_STATE_ACTIVE if self.armed else MAV_STATE_STANDBY


class Rate:
    """A wall-clock rate; due() says whether to send now (never bursts to catch up)."""

    def __init__(self, hz: float) -> None:
        self.set(hz)

    def set(self, hz: float) -> None:
        self.period = math.inf if hz <= 0 else 1.0 / hz
        self.next = 0.0

    def due(self, now: float) -> bool:
        if now < self.next:
            return False
        self.next = max(self.next + self.period, now) if self.next else now + self.period
        return True


class GcsEndpoint:
    def __init__(
        self, link: Link, heartbeat_hz: float, local_position_hz: float, attitude_hz: float
    ):
        self.link = link
        self.mav = link.mav
        self.rates = {
            "HEARTBEAT": Rate(heartbeat_hz),
            "LOCAL_POSITION_NED": Rate(local_position_hz),
            "ATTITUDE": Rate(attitude_hz),
        }

    def heartbeat(self, ident: Identity) -> None:
        mode = px4modes.lookup(ident.mode)
        self.mav.heartbeat_send(
            MAV_TYPE_QUADROTOR,
            MAV_AUTOPILOT_PX4,
            ident.base_mode(),
            mode.custom_mode,
            ident.system_status(),
        )

    def streams(self, now_wall: float, time_boot_ms: int, ident: Identity, s: VehicleState) -> None:
        if self.rates["HEARTBEAT"].due(now_wall):
            self.heartbeat(ident)
        if self.rates["LOCAL_POSITION_NED"].due(now_wall):
            n, e, d = frames.enu_to_ned(s.position_m)
            vn, ve, vd = frames.enu_to_ned(s.velocity_mps)
            self.mav.local_position_ned_send(time_boot_ms, n, e, d, vn, ve, vd)
        if self.rates["ATTITUDE"].due(now_wall):
            r, p, y = frames.euler_internal_to_ned(s.euler_rad)
            wx, wy, wz = frames.flu_to_frd(s.body_rate_radps)
            self.mav.attitude_send(time_boot_ms, r, p, y, wx, wy, wz)

    def ack(self, msg, command: int, result: int, text: str = "") -> None:
        self.mav.command_ack_send(
            command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )

    def statustext(self, severity: int, text: str) -> None:
        self.mav.statustext_send(severity, text[:50].encode())
