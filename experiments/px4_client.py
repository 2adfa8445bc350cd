"""A plain-pymavlink client of PX4's API link (one receive loop, no MAVSDK): the e2e tests
and `make compare` (experiments/px4_offboard.py) drive PX4 through it.

Everything waits on conditions with a wall-clock budget; what PX4 last said is kept in
`Px4Client.last` (one message per type) and its STATUSTEXTs in `texts`, so a failure can say
what PX4 was doing.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

mavlink = mavutil.mavlink
EARTH_RADIUS_M = 6378137.0  # PX4's map projection (WGS-84 equatorial radius)
PX4_MODES = {"TAKEOFF": (4, 2), "LOITER": (4, 3), "LAND": (4, 6), "OFFBOARD": (6, 0)}


class Px4Client:
    def __init__(self, url: str) -> None:
        self.m = mavutil.mavlink_connection(url, source_system=255, source_component=190)
        self.last: dict[str, Any] = {}
        self.texts: list[str] = []
        self.acks: dict[int, int] = {}
        self.sysid = 0
        self.on_message: Callable[[Any], None] | None = None

    def close(self) -> None:
        self.m.close()

    # --- the one receive loop --------------------------------------------------------------
    def pump(self, timeout_s: float = 0.05) -> None:
        msg = self.m.recv_match(blocking=True, timeout=timeout_s)
        while msg is not None:
            t = msg.get_type()
            if t != "BAD_DATA" and msg.get_srcComponent() == 1:
                self.last[t] = msg
                if t == "HEARTBEAT":
                    self.sysid = msg.get_srcSystem()
                elif t == "STATUSTEXT":
                    self.texts.append(msg.text)
                elif t == "COMMAND_ACK":
                    self.acks[msg.command] = msg.result
                if self.on_message is not None:
                    self.on_message(msg)
            msg = self.m.recv_match(blocking=False)

    def wait(self, pred: Callable[[], Any], timeout_s: float, what: str,
             every: Callable[[], None] | None = None, every_s: float = 1.0) -> Any:  # fmt: skip
        """Pump until pred() is truthy; `every()` runs at once and then each every_s."""
        end = time.monotonic() + timeout_s
        next_every = 0.0
        while time.monotonic() < end:
            if every is not None and time.monotonic() >= next_every:
                every()
                next_every = time.monotonic() + every_s
            self.pump()
            v = pred()
            if v:
                return v
        raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}; "
                             f"PX4 said: {self.texts[-8:]}")  # fmt: skip

    # --- state -----------------------------------------------------------------------------
    @property
    def armed(self) -> bool:
        hb = self.last.get("HEARTBEAT")
        return bool(hb and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def mode_is(self, name: str) -> bool:
        hb = self.last.get("HEARTBEAT")
        if hb is None:
            return False
        main, sub = PX4_MODES[name]
        cm = hb.custom_mode
        return (cm >> 16) & 0xFF == main and (sub == 0 or (cm >> 24) & 0xFF == sub)

    def ned(self) -> tuple[float, float, float] | None:
        p = self.last.get("LOCAL_POSITION_NED")
        return None if p is None else (p.x, p.y, p.z)

    def landed(self) -> bool:
        e = self.last.get("EXTENDED_SYS_STATE")
        return bool(e and e.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND)

    # --- commands --------------------------------------------------------------------------
    def command(self, cmd: int, *params: float) -> None:
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        self.acks.pop(cmd, None)
        self.m.mav.command_long_send(self.sysid, 1, cmd, 0, *p)

    def set_mode(self, name: str) -> None:
        main, sub = PX4_MODES[name]
        self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                     main, sub)  # fmt: skip

    def request_interval(self, msg_id: int, hz: float) -> None:
        self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)

    def arm(self) -> None:
        self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def reposition_ned(self, north_m: float, east_m: float, up_m: float,
                       home: tuple[float, float, float]) -> None:  # fmt: skip
        """DO_REPOSITION to a local NED offset from home (lat deg, lon deg, alt m AMSL)."""
        lat0, lon0, alt0 = home
        lat = lat0 + math.degrees(north_m / EARTH_RADIUS_M)
        lon = lon0 + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
        self.m.mav.command_int_send(
            self.sysid, 1, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_DO_REPOSITION, 0, 0,
            -1, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, math.nan,
            round(lat * 1e7), round(lon * 1e7), alt0 + up_m,
        )  # fmt: skip
