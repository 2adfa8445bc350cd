"""Ground-station side: which handler gets which MAVLink message, and the offboard setpoint
intake.

`GcsRouter` maps a message type (or a type prefix such as "PARAM_") to a handler
`(endpoint, msg, now_wall_s) -> None`, and ticks the services that stream on their own (the
parameter list, mission retries). To add a GCS-side feature (FTP, LOG_REQUEST_*, a new
message): build a service with a `tick(now_wall_s)` and its handlers, and `add()` it where the
autopilot is wired (autopilot/cli.py) or in `Autopilot.__post_init__` (autopilot/loop.py); a
self-contained protocol that recognises its own messages can instead be a `GcsService`
appended to `services` (autopilot/onboard.py does so for FTP and the log protocol).
Every handler runs in the loop thread, outside the control path: the loop calls the router
only between plant steps, never between a sensor sample and its answer.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from autopilot.counters import Counters
from autopilot.flight import offboard
from autopilot.flight.offboard import OffboardSetpoint
from autopilot.mavlink.gcs import GcsEndpoint
from autopilot.types import VehicleState
from quadsil import mav

MessageHandler = Callable[[GcsEndpoint, Any, float], None]

# An offboard stream is "alive" for OFFBOARD mode entry with a setpoint this recent (PX4 wants
# >= 2 Hz before it switches).
OFFBOARD_ALIVE_S = 0.5
SETPOINT_WARNING_EVERY_S = 2.0  # one STATUSTEXT per kind of refusal, not one per message


class Ticking(Protocol):
    def tick(self, now_wall_s: float) -> None: ...


class GcsService(Protocol):
    """A self-contained GCS-side protocol (FTP, the log protocol): offered every message no
    route took, ticked with the others, asked first by MAV_CMD_REQUEST_MESSAGE, closed at
    exit (autopilot/mavlink/ftp_service.py, log_server.py)."""

    def handle(self, ep: GcsEndpoint, msg: Any) -> bool: ...

    def tick(self, now_wall_s: float) -> None: ...

    def request(self, ep: GcsEndpoint, msg_id: int, time_boot_ms: int) -> bool: ...

    def close(self) -> None: ...


class GcsRouter:
    """Message type -> handler. An exact type wins over a prefix; unrouted messages are
    ignored (a GCS sends many we do not serve)."""

    def __init__(self) -> None:
        self._by_type: dict[str, MessageHandler] = {}
        self._by_prefix: list[tuple[str, MessageHandler]] = []
        self._services: list[Ticking] = []
        self.services: list[GcsService] = []  # append to add one (autopilot/onboard.py)

    def on(self, msg_type: str, handler: MessageHandler) -> None:
        self._by_type[msg_type] = handler

    def on_prefix(self, prefix: str, handler: MessageHandler) -> None:
        self._by_prefix.append((prefix, handler))

    def add(self, service: Ticking) -> None:
        """A service whose `tick(now_wall_s)` runs at every housekeeping pass (~200 Hz)."""
        self._services.append(service)

    def route(self, ep: GcsEndpoint, msg: Any, now_wall_s: float) -> bool:
        kind = msg.get_type()
        handler = self._by_type.get(kind)
        if handler is None:
            handler = next((h for p, h in self._by_prefix if kind.startswith(p)), None)
        if handler is None:
            return any(sv.handle(ep, msg) for sv in self.services)
        handler(ep, msg, now_wall_s)
        return True

    def tick(self, now_wall_s: float) -> None:
        for s in self._services:
            s.tick(now_wall_s)
        for sv in self.services:
            sv.tick(now_wall_s)

    def request(self, ep: GcsEndpoint, msg_id: int, time_boot_ms: int) -> bool:
        """MAV_CMD_REQUEST_MESSAGE for a message a service sends (True: it did)."""
        return any(sv.request(ep, msg_id, time_boot_ms) for sv in self.services)

    def close(self) -> None:
        for sv in self.services:
            sv.close()


@dataclass
class SetpointIntake:
    """SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT: decoded and checked (autopilot.flight.
    offboard), refusals said at most every 2 s per kind; the time of the last good one feeds
    the offboard-loss monitor (wall clock: the GCS's stream lives there)."""

    sysid: int
    counters: Counters
    state: Callable[[], VehicleState]
    deliver: Callable[[OffboardSetpoint], None]
    last_setpoint_s: float | None = None
    _warned: dict[str, float] = field(default_factory=dict)

    def alive(self, now_wall_s: float) -> bool:
        last = self.last_setpoint_s
        return last is not None and now_wall_s - last < OFFBOARD_ALIVE_S

    def on_local_ned(self, ep: GcsEndpoint, msg: Any, now_wall_s: float) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        st = self.state()
        sp = offboard.decode(
            int(msg.type_mask),
            int(msg.coordinate_frame),
            (msg.x, msg.y, msg.z),
            (msg.vx, msg.vy, msg.vz),
            (msg.afx, msg.afy, msg.afz),
            msg.yaw,
            msg.yaw_rate,
            st.position_m,
            st.euler_rad[2],
        )
        if isinstance(sp, str):
            self.refuse(ep, sp, now_wall_s)
            return
        self.counters.setpoints += 1
        self.last_setpoint_s = now_wall_s
        self.deliver(sp)

    def on_global_int(self, ep: GcsEndpoint, msg: Any, now_wall_s: float) -> None:
        if msg.target_system in (0, self.sysid):  # not supported: refused, and said so
            self.refuse(ep, "GLOBAL_INT unsupported", now_wall_s)

    def refuse(self, ep: GcsEndpoint, why: str, now_wall_s: float) -> None:
        self.counters.rejected_setpoints += 1
        key = why.split(":")[0]  # the kind of refusal, without the values
        if now_wall_s - self._warned.get(key, -math.inf) > SETPOINT_WARNING_EVERY_S:
            self._warned[key] = now_wall_s
            ep.statustext(mav.SEV_WARNING, f"Offboard setpoint refused: {why}")
