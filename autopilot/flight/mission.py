"""Missions, pure: item checks, items -> a plan in the internal ENU frame -> one smooth
min-jerk trajectory (`Waypoints`) through every waypoint.

Supported items (PX4 semantics for a multicopter):
  NAV_TAKEOFF (22): climb vertically at the start position to the item's altitude (skipped
                    when already higher); its latitude/longitude are not used.
  NAV_WAYPOINT (16): fly through the point (param1 hold, param2 acceptance radius, param4 yaw:
                    accepted and kept for download, not flown: the path is one smooth curve).
  NAV_LAND (21):    fly to the point (lat = lon = 0: where the vehicle is) at the last
                    altitude, then the flight logic lands; it must be the last item.
Frames: GLOBAL / GLOBAL_INT (altitude AMSL), GLOBAL_RELATIVE_ALT(_INT) (altitude above home),
LOCAL_NED (metres from the local origin, z down). Coordinates are kept as sent (x, y as the
MISSION_ITEM_INT integers: deg * 1e7, or m * 1e4 in LOCAL_NED) so a download returns them
unchanged. The plan uses `origin` (the local frame's geodetic origin) for positions and `home`
for relative altitudes and the geofence distances.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

from autopilot.params import AutopilotParams
from autopilot.trajectory.waypoints import Waypoints
from quadsil import frames
from quadsil.frames import GeoOrigin, Vec3
from quadsil.mav import mavlink

MAV_CMD_NAV_WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT
MAV_CMD_NAV_LAND = mavlink.MAV_CMD_NAV_LAND
MAV_CMD_NAV_TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF
# DO_CHANGE_SPEED (param1 speed type: 0 air, 1 ground, 2 climb, 3 descent; param2 m/s, -1 or
# NaN: no change), as MAVSDK's mission plugin sends after a waypoint with a speed. A
# multicopter has no airspeed: 0 and 1 both set the horizontal cruise speed; climb and
# descent speeds are accepted and not used (the flight limits bound them).
MAV_CMD_DO_CHANGE_SPEED = 178
SUPPORTED_COMMANDS = (
    MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF, MAV_CMD_DO_CHANGE_SPEED
)  # fmt: skip
MAV_FRAME_MISSION = 2  # DO_* items: no position

MAV_FRAME_GLOBAL = mavlink.MAV_FRAME_GLOBAL
MAV_FRAME_LOCAL_NED = mavlink.MAV_FRAME_LOCAL_NED
MAV_FRAME_GLOBAL_RELATIVE_ALT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
MAV_FRAME_GLOBAL_INT = mavlink.MAV_FRAME_GLOBAL_INT
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
GLOBAL_FRAMES = (MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT)
RELATIVE_FRAMES = (MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
SUPPORTED_FRAMES = (*GLOBAL_FRAMES, *RELATIVE_FRAMES, MAV_FRAME_LOCAL_NED)

# MAV_MISSION_RESULT
MAV_MISSION_ACCEPTED = mavlink.MAV_MISSION_ACCEPTED
MAV_MISSION_ERROR = mavlink.MAV_MISSION_ERROR
MAV_MISSION_UNSUPPORTED_FRAME = mavlink.MAV_MISSION_UNSUPPORTED_FRAME
MAV_MISSION_UNSUPPORTED = mavlink.MAV_MISSION_UNSUPPORTED
MAV_MISSION_NO_SPACE = mavlink.MAV_MISSION_NO_SPACE
MAV_MISSION_INVALID = mavlink.MAV_MISSION_INVALID
MAV_MISSION_INVALID_PARAM1 = mavlink.MAV_MISSION_INVALID_PARAM1
MAV_MISSION_INVALID_PARAM4 = mavlink.MAV_MISSION_INVALID_PARAM4
MAV_MISSION_INVALID_PARAM5_X = mavlink.MAV_MISSION_INVALID_PARAM5_X
MAV_MISSION_INVALID_PARAM6_Y = mavlink.MAV_MISSION_INVALID_PARAM6_Y
MAV_MISSION_INVALID_PARAM7 = mavlink.MAV_MISSION_INVALID_PARAM7
MAV_MISSION_INVALID_SEQUENCE = mavlink.MAV_MISSION_INVALID_SEQUENCE
MAV_MISSION_DENIED = mavlink.MAV_MISSION_DENIED
MAV_MISSION_OPERATION_CANCELLED = mavlink.MAV_MISSION_OPERATION_CANCELLED

DEG_E7 = 1e7
LOCAL_E4 = 1e4  # MISSION_ITEM_INT local frames: x, y = metres * 1e4
SANE_DIST_M = 50_000.0  # with the geofence off, still refuse a point this far from home
SANE_ALT_M = 10_000.0
# Peak speed of a rest-to-rest minimum-jerk quintic is 15/8 of its mean speed; its peak
# acceleration is 10/sqrt(3) D/T^2.
QUINTIC_PEAK_SPEED = 1.875
QUINTIC_PEAK_ACCEL = 10.0 / math.sqrt(3.0)


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT as received (x, y integers: see the module doc)."""

    seq: int
    frame: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = math.nan
    x: int = 0
    y: int = 0
    z: float = 0.0
    autocontinue: int = 1
    current: int = 0

    @property
    def is_global(self) -> bool:
        return self.frame in GLOBAL_FRAMES or self.frame in RELATIVE_FRAMES

    @property
    def lat_deg(self) -> float:
        return self.x / DEG_E7

    @property
    def lon_deg(self) -> float:
        return self.y / DEG_E7


@dataclass(frozen=True)
class MissionLimits:
    """Bounds an item must meet; `from_params` reads them from the autopilot parameters."""

    min_alt_m: float = 0.5  # above home, for takeoff and waypoints
    max_alt_m: float = 50.0  # above home (GF_MAX_VER_DIST; inf when off)
    max_hor_dist_m: float = 100.0  # from home (GF_MAX_HOR_DIST; SANE_DIST_M when off)
    max_items: int = 256

    @staticmethod
    def from_params(p: AutopilotParams) -> MissionLimits:
        g = p.geofence
        return MissionLimits(
            min_alt_m=p.mission.min_alt_m,
            max_alt_m=g.max_ver_dist_m if g.max_ver_dist_m > 0 else SANE_ALT_M,
            max_hor_dist_m=min(g.max_hor_dist_m, SANE_DIST_M)
            if g.max_hor_dist_m > 0
            else SANE_DIST_M,
            max_items=p.mission.max_items,
        )


class MissionError(ValueError):
    """A refused item or mission: `result` is the MAV_MISSION_RESULT to send."""

    def __init__(self, result: int, reason: str) -> None:
        self.result = result
        self.reason = reason
        super().__init__(reason)


def item_from_float(
    seq: int,
    frame: int,
    command: int,
    params: Sequence[float],
    x: float,
    y: float,
    z: float,
    autocontinue: int = 1,
    current: int = 0,
) -> MissionItem:
    """A MISSION_ITEM (float x, y) as a MissionItem; a non-finite x or y is refused here."""
    if not math.isfinite(x):
        raise MissionError(MAV_MISSION_INVALID_PARAM5_X, f"item {seq}: x/latitude {x}")
    if not math.isfinite(y):
        raise MissionError(MAV_MISSION_INVALID_PARAM6_Y, f"item {seq}: y/longitude {y}")
    scale = LOCAL_E4 if frame == MAV_FRAME_LOCAL_NED else DEG_E7
    xi, yi = round(x * scale), round(y * scale)
    if not (abs(xi) < 2**31 and abs(yi) < 2**31):
        raise MissionError(MAV_MISSION_INVALID_PARAM5_X, f"item {seq}: x/y out of range")
    p1, p2, p3, p4 = (float(v) for v in params)
    return MissionItem(seq, frame, command, p1, p2, p3, p4, xi, yi, float(z), autocontinue, current)


def item_position_enu(item: MissionItem, home: GeoOrigin, origin: GeoOrigin) -> Vec3:
    """The item's position in the internal ENU frame about `origin`, m."""
    if item.frame == MAV_FRAME_LOCAL_NED:
        return frames.ned_to_enu((item.x / LOCAL_E4, item.y / LOCAL_E4, item.z))
    alt_amsl = item.z + (home.alt_m if item.frame in RELATIVE_FRAMES else 0.0)
    return frames.ned_to_enu(origin.geodetic_to_ned(item.lat_deg, item.lon_deg, alt_amsl))


def _here(item: MissionItem) -> bool:
    """Takeoff and land with lat = lon = 0: at the vehicle's position (no point to check)."""
    return item.command != MAV_CMD_NAV_WAYPOINT and item.is_global and item.x == 0 == item.y


def _check_speed(item: MissionItem) -> None:
    s = item.seq
    if item.frame not in (*SUPPORTED_FRAMES, MAV_FRAME_MISSION):
        raise MissionError(MAV_MISSION_UNSUPPORTED_FRAME, f"item {s}: frame {item.frame}")
    if math.isinf(item.param1) or math.isinf(item.param2):
        raise MissionError(MAV_MISSION_INVALID_PARAM1, f"item {s}: speed {item.param2}")
    if not math.isnan(item.param1) and int(item.param1) not in (0, 1, 2, 3):
        raise MissionError(MAV_MISSION_INVALID_PARAM1, f"item {s}: speed type {item.param1:g}")
    v = item.param2
    if not (math.isnan(v) or v == -1 or v > 0):
        raise MissionError(MAV_MISSION_INVALID_PARAM1 + 1, f"item {s}: speed {v:g} m/s")


def requested_speed_mps(item: MissionItem) -> float | None:
    """The horizontal speed a DO_CHANGE_SPEED item asks for, or None (no change)."""
    kind = 1 if math.isnan(item.param1) else int(item.param1)
    v = item.param2
    if kind not in (0, 1) or math.isnan(v) or v <= 0:
        return None
    return float(v)


def check_item(
    item: MissionItem, home: GeoOrigin | None, origin: GeoOrigin | None, limits: MissionLimits
) -> None:
    """Raise MissionError (with the MAV_MISSION_RESULT) unless the item can be flown."""
    s = item.seq
    if item.command not in SUPPORTED_COMMANDS:
        raise MissionError(MAV_MISSION_UNSUPPORTED, f"item {s}: command {item.command} unsupported")
    if item.command == MAV_CMD_DO_CHANGE_SPEED:
        _check_speed(item)
        return
    if item.frame not in SUPPORTED_FRAMES:
        raise MissionError(
            MAV_MISSION_UNSUPPORTED_FRAME, f"item {s}: frame {item.frame} unsupported"
        )
    # params 1-4: NaN means "unset" (MAVLink), infinity is never meant
    for k, v in enumerate((item.param1, item.param2, item.param3, item.param4)):
        if math.isinf(v):
            raise MissionError(MAV_MISSION_INVALID_PARAM1 + k, f"item {s}: param{k + 1} {v}")
    if item.command == MAV_CMD_NAV_WAYPOINT and item.param1 < 0:
        raise MissionError(MAV_MISSION_INVALID_PARAM1, f"item {s}: hold time {item.param1:g} < 0")
    if not math.isfinite(item.z):
        raise MissionError(MAV_MISSION_INVALID_PARAM7, f"item {s}: altitude {item.z}")
    if item.is_global:
        if abs(item.x) > 90 * DEG_E7:
            raise MissionError(MAV_MISSION_INVALID_PARAM5_X, f"item {s}: latitude {item.lat_deg:g}")
        if abs(item.y) > 180 * DEG_E7:
            raise MissionError(
                MAV_MISSION_INVALID_PARAM6_Y, f"item {s}: longitude {item.lon_deg:g}"
            )
    if home is None or origin is None:
        raise MissionError(MAV_MISSION_ERROR, f"item {s}: no home position yet")
    e, n, u = item_position_enu(item, home, origin)
    he, hn, hu = frames.ned_to_enu(origin.geodetic_to_ned(home.lat_deg, home.lon_deg, home.alt_m))
    alt = u - hu
    if item.command != MAV_CMD_NAV_LAND and alt < limits.min_alt_m:
        raise MissionError(
            MAV_MISSION_INVALID_PARAM7, f"item {s}: alt {alt:.1f} m < {limits.min_alt_m:g} m"
        )
    if alt > limits.max_alt_m:
        raise MissionError(
            MAV_MISSION_INVALID_PARAM7, f"item {s}: alt {alt:.1f} m > {limits.max_alt_m:g} m"
        )
    if not _here(item):
        d = math.hypot(e - he, n - hn)
        if d > limits.max_hor_dist_m:
            raise MissionError(
                MAV_MISSION_INVALID, f"item {s}: {d:.0f} m from home > {limits.max_hor_dist_m:g} m"
            )


@dataclass(frozen=True)
class MissionPlan:
    """A checked mission in the internal ENU frame (about `origin`)."""

    takeoff_alt_m: float | None  # ENU z to climb to first; None: no takeoff item
    takeoff_seq: int | None
    points_enu: tuple[Vec3, ...]  # waypoints, then the land spot (z NaN: the altitude before)
    point_seqs: tuple[int, ...]  # the item each point came from
    land_seq: int | None  # the NAV_LAND item (last), None: hover at the last point
    land_here: bool = False  # NAV_LAND at lat = lon = 0: land where the path ends
    # DO_CHANGE_SPEED: the lowest horizontal speed asked for, flown for the whole path (one
    # speed per mission: the path is one smooth trajectory); None: the cruise speed
    speed_mps: float | None = None
    # (point item, DO_* item after it): the DO item is "reached" with that point (as PX4
    # reports it as it passes; MAVSDK's is_mission_finished waits for the last item)
    followers: tuple[tuple[int, int], ...] = ()


def plan_mission(
    items: Sequence[MissionItem], home: GeoOrigin, origin: GeoOrigin | None = None
) -> MissionPlan:
    """Items (each already `check_item`-ed) -> a plan; MissionError for an unflyable order."""
    origin = origin or home
    if not items:
        raise MissionError(MAV_MISSION_INVALID, "empty mission")
    takeoff_alt = takeoff_seq = land_seq = None
    land_here = False
    speed: float | None = None
    followers: list[tuple[int, int]] = []
    last_point: int | None = None
    pending: list[int] = []  # DO items before any point: reached with the first one
    points: list[Vec3] = []
    seqs: list[int] = []
    for i, it in enumerate(items):
        if it.seq != i:
            raise MissionError(MAV_MISSION_INVALID_SEQUENCE, f"item {i} has seq {it.seq}")
        if land_seq is not None:
            raise MissionError(MAV_MISSION_INVALID_SEQUENCE, f"item {i} after NAV_LAND")
        if it.command == MAV_CMD_NAV_TAKEOFF:
            if i != 0:
                raise MissionError(MAV_MISSION_INVALID_SEQUENCE, f"NAV_TAKEOFF at item {i}, not 0")
            takeoff_alt, takeoff_seq = item_position_enu(it, home, origin)[2], i
        elif it.command == MAV_CMD_NAV_WAYPOINT:
            points.append(item_position_enu(it, home, origin))
            seqs.append(i)
        elif it.command == MAV_CMD_DO_CHANGE_SPEED:
            v = requested_speed_mps(it)
            if v is not None:
                speed = v if speed is None else min(speed, v)
            if last_point is None:
                pending.append(i)
            else:
                followers.append((last_point, i))
            continue
        elif it.command == MAV_CMD_NAV_LAND:
            land_seq = i
            if _here(it):
                land_here = True
            else:
                e, n, _ = item_position_enu(it, home, origin)
                points.append((e, n, math.nan))  # NaN z: at the altitude before it
                seqs.append(i)
        else:
            raise MissionError(MAV_MISSION_UNSUPPORTED, f"item {i}: command {it.command}")
        last_point = i
        followers += [(i, d) for d in pending]
        pending = []
    return MissionPlan(
        takeoff_alt, takeoff_seq, tuple(points), tuple(seqs), land_seq, land_here, speed,
        tuple(followers),
    )  # fmt: skip


@dataclass(frozen=True)
class MissionTrajectory:
    """The plan as one trajectory from the start state. `point_seqs[i]` is the item reached at
    `trajectory.times_s[i]` (-1: the start point)."""

    trajectory: Waypoints
    point_seqs: tuple[int, ...]
    land_seq: int | None
    followers: tuple[tuple[int, int], ...] = ()  # MissionPlan.followers

    @property
    def times_s(self) -> tuple[float, ...]:
        return self.trajectory.times_s

    def reached_between(self, t0_s: float, t1_s: float) -> list[int]:
        """Items whose point the trajectory passes in (t0, t1], in order (each item once)."""
        out: list[int] = []
        for t, s in zip(self.times_s, self.point_seqs, strict=True):
            if s >= 0 and t0_s < t <= t1_s and s not in out:
                out.append(s)
                out += [d for p, d in self.followers if p == s]
        return out


def mission_speed_mps(
    p: AutopilotParams, points: Sequence[Vec3], requested_mps: float | None = None
) -> tuple[float, float]:
    """(mean segment speed, min segment time) so that each rest-to-rest quintic segment's peak
    speed and acceleration stay within the flight limits (interior points are flown through,
    which lowers the peaks of straight runs); `requested_mps` (DO_CHANGE_SPEED) lowers the
    peak further, never raises it past the limits."""
    f, m = p.flight, p.mission
    v_peak = min(m.cruise_speed_mps, f.max_speed_xy_mps)
    if requested_mps is not None:
        v_peak = min(v_peak, requested_mps)
    a_peak = f.max_accel_xy_mps2
    for a, b in itertools.pairwise(points):
        dz = b[2] - a[2]
        if abs(dz) > 1e-6:
            v_peak = min(v_peak, f.max_speed_up_mps if dz > 0 else f.max_speed_down_mps)
            if dz > 0:
                a_peak = min(a_peak, f.max_accel_up_mps2)
    v_mean = v_peak / QUINTIC_PEAK_SPEED
    # a segment of length D at mean speed v takes D / v; its peak acceleration
    # QUINTIC_PEAK_ACCEL v^2 / D exceeds a_peak below D* = K v^2 / a_peak, so a floor of
    # T >= K v / a_peak on every segment keeps the acceleration within bounds
    min_seg = max(1.0, QUINTIC_PEAK_ACCEL * v_mean / a_peak)
    return v_mean, min_seg


def mission_trajectory(
    plan: MissionPlan, start_enu: Vec3, params: AutopilotParams, yaw_rad: float = 0.0
) -> MissionTrajectory:
    """One smooth path: the start, the takeoff climb (if any), every point, at rest at the end."""
    pts: list[Vec3] = [tuple(float(c) for c in start_enu)]  # type: ignore[list-item]
    seqs = [-1]
    z = pts[0][2]
    if plan.takeoff_alt_m is not None and plan.takeoff_seq is not None:
        z = max(z, plan.takeoff_alt_m)
        pts.append((pts[0][0], pts[0][1], z))
        seqs.append(plan.takeoff_seq)
    for p, s in zip(plan.points_enu, plan.point_seqs, strict=True):
        q = (p[0], p[1], z if math.isnan(p[2]) else p[2])
        pts.append(q)
        seqs.append(s)
        z = q[2]
    if len(pts) == 1:  # nothing to fly to (land here at once): a hover segment
        pts.append(pts[0])
        seqs.append(-1)
    speed, min_seg = mission_speed_mps(params, pts, plan.speed_mps)
    traj = Waypoints(tuple(pts), speed_mps=speed, min_segment_s=min_seg, yaw_rad=yaw_rad)
    return MissionTrajectory(traj, tuple(seqs), plan.land_seq, plan.followers)
