"""Failsafes as pure monitors: the time and what they watch in, an `Action` (or None) out.

Each monitor keeps only its own memory (since when a link is lost, whether a breach was
already told) and never touches the flight logic, a socket or a clock: the loop
(`autopilot.loop`) feeds it and applies what it returns with `apply()`. So each can be tested
without a process (tests/unit/test_failsafe_monitors.py). Parameters are read at every call, so
a PARAM_SET takes effect at once. Names and values follow PX4 (docs/failsafes.md).

Time: `now_s` is whatever clock the trigger is defined on (the wall clock for the GCS link,
the offboard stream and the sensor stream; the control tick for geofence and estimator).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

from autopilot.params import FailsafeParams, GeofenceParams
from quadsil import mav
from quadsil.frames import Vec3

# What a monitor asks for.
HOLD = "hold"  # AUTO.LOITER where it is (brake to a stop)
RETURN = "return"  # AUTO.RTL to home, then land
LAND = "land"  # AUTO.LAND (refused on the ground: nothing to do)
FAILSAFE_LAND = "failsafe_land"  # descend in the air, disarm on the ground (estimate untrusted)
GOTO = "goto"  # fly to `target_m` (the geofence's way back inside)
WARN = "warn"  # tell only

# MAV_SEVERITY
CRITICAL, WARNING, NOTICE = mav.SEV_CRITICAL, mav.SEV_WARNING, mav.SEV_NOTICE

# COM_OBL_RC_ACT (PX4's enum; without RC, 0 "position mode" is a position hold too)
OBL_POSITION, OBL_RETURN, OBL_LAND, OBL_HOLD = 0, 3, 4, 5
# NAV_DLL_ACT
DLL_DISABLED, DLL_HOLD, DLL_RETURN, DLL_LAND = 0, 1, 2, 3
# GF_ACTION
GF_NONE, GF_WARN, GF_HOLD, GF_RETURN, GF_LAND = 0, 1, 2, 3, 5


@dataclass(frozen=True)
class Action:
    """What the loop must do. `text` (with `severity`) is said on every GCS link, before the
    action's own messages; `target_m` is the GOTO target (local ENU, m)."""

    kind: str | None  # one of the kinds above; None: only say `text`
    text: str = ""
    severity: int = WARNING
    target_m: Vec3 | None = None
    reason: str = ""  # FAILSAFE_LAND: why (the flight logic says it)


class FlightActions(Protocol):
    """The part of `FlightLogic` an action drives."""

    def hold(self) -> tuple[bool, str]: ...

    def land(self) -> tuple[bool, str]: ...

    def return_to_launch(self, home_xy: tuple[float, float] = (0.0, 0.0)) -> None: ...

    def goto(self, target_m: Vec3, yaw_rad: float | None) -> tuple[bool, str]: ...

    def failsafe_land(self, reason: str) -> None: ...


def apply(action: Action, flight: FlightActions, home_xy: tuple[float, float]) -> bool:
    """Carry `action` out on `flight`; False when the flight logic refused it (a refused LAND
    holds instead, so a monitor watching a mode does not fire again at every pass)."""
    k = action.kind
    if k == HOLD:
        return flight.hold()[0]
    if k == RETURN:
        flight.return_to_launch(home_xy)
        return True
    if k == LAND:
        if flight.land()[0]:
            return True
        flight.hold()  # refused (not flying): at least leave the mode that lost its input
        return False
    if k == FAILSAFE_LAND:
        flight.failsafe_land(action.reason)
        return True
    if k == GOTO and action.target_m is not None:
        return flight.goto(action.target_m, None)[0]
    return True


# --- GCS data link -------------------------------------------------------------------------
@dataclass
class GcsLinkMonitor:
    """PX4's data-link loss failsafe: no GCS HEARTBEAT for COM_DL_LOSS_T while flying: hold;
    COM_FAIL_ACT_T later, NAV_DLL_ACT (1 hold, 2 return, 3 land). Off (0) by default, and
    never armed before a ground station was heard at all."""

    lost_since_s: float | None = None
    active: str | None = None  # "gcs link lost" / "gcs link lost: acting" / None

    def update(
        self, now_s: float, last_heartbeat_s: float | None, flying: bool, p: FailsafeParams
    ) -> Action | None:
        if last_heartbeat_s is None or p.gcs_loss_action == DLL_DISABLED:
            return None
        if now_s - last_heartbeat_s <= p.gcs_loss_timeout_s:
            if self.lost_since_s is None:
                return None
            self.lost_since_s, self.active = None, None
            return Action(None, "GCS link regained", NOTICE)
        if self.lost_since_s is None:
            self.lost_since_s = now_s
            if not flying:
                return None  # lost on the ground: nothing to protect (and no action later)
            self.active = "gcs link lost"
            return Action(HOLD, "Failsafe: GCS link lost: holding", CRITICAL)
        if (
            flying
            and self.active == "gcs link lost"
            and now_s - self.lost_since_s > p.action_delay_s
        ):
            self.active = "gcs link lost: acting"
            if p.gcs_loss_action == DLL_RETURN:
                return Action(RETURN, "Failsafe: GCS link lost: returning", CRITICAL)
            if p.gcs_loss_action == DLL_LAND:
                return Action(LAND, "Failsafe: GCS link lost: landing", CRITICAL)
        return None


# --- offboard setpoint stream --------------------------------------------------------------
@dataclass
class OffboardLossMonitor:
    """OFFBOARD with no setpoint for COM_OF_LOSS_T: COM_OBL_RC_ACT (0 and 5 hold, 3 return,
    4 land). A hold that is still a hold QS_OBL_LAND_T later lands (0: never)."""

    holding_since_s: float | None = None

    def update(
        self,
        now_s: float,
        last_setpoint_s: float | None,
        mode: str,
        armed: bool,
        p: FailsafeParams,
    ) -> Action | None:
        if (
            mode == "OFFBOARD"
            and armed
            and last_setpoint_s is not None
            and now_s - last_setpoint_s > p.offboard_loss_timeout_s
        ):
            act = p.offboard_loss_action
            if act == OBL_RETURN:
                self.holding_since_s = None
                return Action(RETURN, "Offboard stream lost: returning", WARNING)
            if act == OBL_LAND:
                self.holding_since_s = None
                return Action(LAND, "Offboard stream lost: landing", WARNING)
            self.holding_since_s = now_s
            return Action(HOLD, "Offboard stream lost: holding position", WARNING)
        if self.holding_since_s is None:
            return None
        if mode != "AUTO.LOITER" or not armed:
            self.holding_since_s = None  # someone chose another mode: no longer ours
            return None
        if p.offboard_loss_land_s > 0 and now_s - self.holding_since_s > p.offboard_loss_land_s:
            self.holding_since_s = None
            return Action(LAND, "Offboard stream still lost: landing", WARNING)
        return None


# --- geofence ------------------------------------------------------------------------------
def inside_fence(p_enu: Vec3, home_enu: Vec3, gf: GeofenceParams) -> bool:
    """Inside the cylinder of GF_MAX_HOR_DIST about home and below GF_MAX_VER_DIST above it
    (0: that limit off)."""
    if gf.max_hor_dist_m > 0 and math.dist(p_enu[:2], home_enu[:2]) > gf.max_hor_dist_m:
        return False
    return not (gf.max_ver_dist_m > 0 and p_enu[2] - home_enu[2] > gf.max_ver_dist_m)


def fence_clamp(p_enu: Vec3, home_enu: Vec3, gf: GeofenceParams) -> Vec3:
    """The point 1 m inside the fence nearest to p (ENU, m)."""
    dx, dy, z = p_enu[0] - home_enu[0], p_enu[1] - home_enu[1], p_enu[2]
    r = math.hypot(dx, dy)
    if gf.max_hor_dist_m > 0 and r > gf.max_hor_dist_m - 1.0:
        k = max(0.0, gf.max_hor_dist_m - 1.0) / r
        dx, dy = dx * k, dy * k
    if gf.max_ver_dist_m > 0:
        z = min(z, home_enu[2] + max(0.5, gf.max_ver_dist_m - 1.0))
    return (home_enu[0] + dx, home_enu[1] + dy, z)


@dataclass
class GeofenceMonitor:
    """A breach while flying: GF_ACTION (1 warn, 2 stop and fly back 1 m inside, 3 return,
    5 land), once per breach; back inside ends it."""

    breached: bool = False

    @property
    def active(self) -> str | None:
        return "geofence breach" if self.breached else None

    def update(
        self, position_enu: Vec3, home_enu: Vec3, flying: bool, gf: GeofenceParams
    ) -> Action | None:
        if gf.action == GF_NONE or not flying:
            self.breached = False
            return None
        if inside_fence(position_enu, home_enu, gf):
            self.breached = False
            return None
        if self.breached:
            return None
        self.breached = True
        text = "Geofence breached"
        if gf.action == GF_WARN:
            return Action(WARN, text, CRITICAL)
        if gf.action == GF_LAND:
            return Action(LAND, text, CRITICAL)
        if gf.action == GF_RETURN:
            return Action(RETURN, text, CRITICAL)
        return Action(GOTO, text, CRITICAL, target_m=fence_clamp(position_enu, home_enu, gf))


# --- sensor stream -------------------------------------------------------------------------
@dataclass
class SensorSilenceMonitor:
    """No HIL_SENSOR for `timeout_s` (QS_SENS_TOUT) while armed. Real time: land. Lockstep:
    simulated time stops with the plant (PX4's lockstep clock does the same), so nothing can
    happen to the vehicle meanwhile and a landing on a wall-clock silence would make the flight
    depend on the machine's load: only say so, once per silence, after at least 1 s."""

    told: bool = False

    def update(
        self,
        now_s: float,
        last_sensor_s: float | None,
        armed: bool,
        lockstep: bool,
        timeout_s: float,
    ) -> Action | None:
        limit = max(timeout_s, 1.0) if lockstep else timeout_s
        silent = last_sensor_s is not None and now_s - last_sensor_s > limit
        if not silent:
            self.told = False
            return None
        if not armed:
            return None
        if lockstep:
            if self.told:
                return None
            self.told = True
            return Action(None, "Plant silent: simulation paused", WARNING)
        return Action(FAILSAFE_LAND, reason="sensor stream lost")


# --- estimator health ----------------------------------------------------------------------
def estimator_action(valid: bool, reason: str, armed: bool) -> Action | None:
    """An estimate that cannot be flown on while armed: descend (disarm on the ground). Asked
    at every control tick while it lasts: the flight logic's landing is idempotent, and a mode
    a GCS chose meanwhile is overridden again."""
    if valid or not armed:
        return None
    return Action(FAILSAFE_LAND, reason=f"estimator: {reason}")


@dataclass
class Monitors:
    """One vehicle's monitors, and the failsafe they hold active (zenoh `status`)."""

    gcs_link: GcsLinkMonitor = field(default_factory=GcsLinkMonitor)
    offboard: OffboardLossMonitor = field(default_factory=OffboardLossMonitor)
    geofence: GeofenceMonitor = field(default_factory=GeofenceMonitor)
    sensors: SensorSilenceMonitor = field(default_factory=SensorSilenceMonitor)

    @property
    def active(self) -> str | None:
        return self.gcs_link.active or self.geofence.active
