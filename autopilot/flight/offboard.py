"""Offboard setpoints: SET_POSITION_TARGET_LOCAL_NED decoded into internal-frame setpoints,
and the reference that follows them within the vehicle's limits.

Accepted type_mask combinations are PX4's for multicopters: position, velocity, acceleration,
position + velocity, position + velocity + acceleration (feed-forward), each with yaw or yaw
rate (or neither). Every group (x/y/z, vx/vy/vz, ax/ay/az) is used whole or ignored whole;
FORCE_SET (force instead of acceleration) is not supported. Frames: MAV_FRAME_LOCAL_NED (1),
MAV_FRAME_LOCAL_OFFSET_NED (7, position relative to the vehicle), MAV_FRAME_BODY_NED (8) and
MAV_FRAME_BODY_OFFSET_NED (9): body frames are the vehicle's heading-aligned frame (x forward,
y right, z down), position relative to the vehicle, as PX4 reads them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.flight.governor import Limits, Segment
from autopilot.types import Reference, Vec3
from quadsil import frames

X_IGNORE, Y_IGNORE, Z_IGNORE = 1, 2, 4
VX_IGNORE, VY_IGNORE, VZ_IGNORE = 8, 16, 32
AX_IGNORE, AY_IGNORE, AZ_IGNORE = 64, 128, 256
FORCE_SET = 512
YAW_IGNORE = 1024
YAW_RATE_IGNORE = 2048
POS = X_IGNORE | Y_IGNORE | Z_IGNORE
VEL = VX_IGNORE | VY_IGNORE | VZ_IGNORE
ACC = AX_IGNORE | AY_IGNORE | AZ_IGNORE

FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED = 1, 7, 8, 9
MAX_ABS_POSITION_M = 10_000.0
MAX_ABS_VELOCITY_MPS = 50.0
MAX_ABS_ACCEL_MPS2 = 30.0


@dataclass(frozen=True, slots=True)
class OffboardSetpoint:
    """One setpoint in the internal frame (ENU, yaw about up); None = not commanded."""

    position_m: Vec3 | None = None
    velocity_mps: Vec3 | None = None
    accel_mps2: Vec3 | None = None
    yaw_rad: float | None = None
    yaw_rate_radps: float | None = None


def decode(
    type_mask: int,
    frame: int,
    pos_ned: Vec3,
    vel_ned: Vec3,
    acc_ned: Vec3,
    yaw_ned: float,
    yaw_rate_ned: float,
    vehicle_position_m: Vec3,
    vehicle_yaw_rad: float,
) -> OffboardSetpoint | str:
    """The setpoint, or a reason (str) why it is refused."""
    if type_mask & FORCE_SET:
        return "force setpoints are not supported"
    groups = []
    for group, bits, values, limit in (
        ("position", POS, pos_ned, MAX_ABS_POSITION_M),
        ("velocity", VEL, vel_ned, MAX_ABS_VELOCITY_MPS),
        ("acceleration", ACC, acc_ned, MAX_ABS_ACCEL_MPS2),
    ):
        used = type_mask & bits
        if used not in (0, bits):
            return "partially ignored x/y/z groups are not supported"
        if used == 0:
            # the group named, so each kind of refusal is reported once (core rate-limits)
            if not all(math.isfinite(v) for v in values):
                return f"non-finite {group}: {_show(values)}"
            if any(abs(v) > limit for v in values):
                return f"{group} beyond {limit:g}: {_show(values)}"
            groups.append(tuple(float(v) for v in values))
        else:
            groups.append(None)
    pos, vel, acc = groups
    if pos is None and vel is None and acc is None:
        return "no position, velocity or acceleration"
    if frame not in (
        FRAME_LOCAL_NED,
        FRAME_LOCAL_OFFSET_NED,
        FRAME_BODY_NED,
        FRAME_BODY_OFFSET_NED,
    ):
        return f"frame {frame} not supported"
    yaw_ned_vehicle = frames.euler_internal_to_ned((0.0, 0.0, vehicle_yaw_rad))[2]
    body = frame in (FRAME_BODY_NED, FRAME_BODY_OFFSET_NED)

    def to_ned(v: Vec3) -> Vec3:
        if not body:
            return v
        c, s = math.cos(yaw_ned_vehicle), math.sin(yaw_ned_vehicle)
        return (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])

    position = None
    if pos is not None:
        p = frames.ned_to_enu(to_ned(pos))
        if frame != FRAME_LOCAL_NED:
            p = tuple(a + b for a, b in zip(p, vehicle_position_m, strict=True))
        position = p
    velocity = None if vel is None else frames.ned_to_enu(to_ned(vel))
    accel = None if acc is None else frames.ned_to_enu(to_ned(acc))
    yaw = None
    if not type_mask & YAW_IGNORE:
        if not math.isfinite(yaw_ned):
            return "non-finite yaw"
        yaw = frames.euler_ned_to_internal((0.0, 0.0, yaw_ned))[2]
    yaw_rate = None
    if not type_mask & YAW_RATE_IGNORE:
        if not math.isfinite(yaw_rate_ned):
            return "non-finite yaw rate"
        yaw_rate = -yaw_rate_ned  # about down -> about up
    return OffboardSetpoint(position, velocity, accel, yaw, yaw_rate)  # type: ignore[arg-type]


def _show(v: Vec3) -> str:
    return ", ".join(f"{x:.4g}" for x in v)


class OffboardFollower:
    """Turns the latest setpoint into a reference the controller can follow.

    Position targets go through the governor (re-planned when the target moves); a position
    with velocity (and acceleration) feed-forward is passed through once the reference is within
    `track_window_m` of it (the client is flying its own trajectory); velocity and acceleration
    setpoints are slewed within the acceleration limits and integrated into the position.
    """

    def __init__(self, start: Reference, limits: Limits, track_window_m: float = 0.5) -> None:
        self.ref = start
        self.lim = limits
        self.track_window_m = track_window_m
        self._seg: Segment | None = None
        self._seg_t0 = 0.0
        self._target: tuple[Vec3, float] | None = None
        self._t: float | None = None

    def update(self, t_s: float, sp: OffboardSetpoint) -> Reference:
        dt = 0.0 if self._t is None else max(0.0, t_s - self._t)
        self._t = t_s
        r = self.ref
        yaw = r.yaw_rad if sp.yaw_rad is None else sp.yaw_rad
        if sp.position_m is not None and sp.velocity_mps is not None and self._near(sp.position_m):
            self._seg = None
            acc = sp.accel_mps2 or (0.0, 0.0, 0.0)
            self.ref = Reference(sp.position_m, sp.velocity_mps, acc, yaw_rad=yaw,
                                 yaw_rate_radps=sp.yaw_rate_radps or 0.0)  # fmt: skip
        elif sp.position_m is not None:
            target = (sp.position_m, yaw)
            if self._target is None or _moved(self._target, target):
                self._seg = Segment(r, sp.position_m, yaw, self.lim)
                self._seg_t0 = t_s
                self._target = target
            assert self._seg is not None
            self.ref = self._seg.sample(t_s - self._seg_t0)
        else:
            self._seg, self._target = None, None
            self.ref = self._integrate(r, sp, dt)
        return self.ref

    def _near(self, p: Vec3) -> bool:
        return math.dist(p, self.ref.position_m) < self.track_window_m

    def _integrate(self, r: Reference, sp: OffboardSetpoint, dt: float) -> Reference:
        a_lim = (self.lim.accel_xy_mps2, self.lim.accel_xy_mps2, self.lim.accel_up_mps2)
        if sp.velocity_mps is not None:
            # Slew the velocity toward the setpoint at the acceleration limit.
            acc = []
            for i in range(3):
                dv = sp.velocity_mps[i] - r.velocity_mps[i]
                a = a_lim[i] if i < 2 or dv > 0 else self.lim.accel_down_mps2
                acc.append(max(-a, min(a, dv / dt)) if dt > 0 else 0.0)
            if sp.accel_mps2 is not None:
                acc = [x + f for x, f in zip(acc, sp.accel_mps2, strict=True)]
        else:
            assert sp.accel_mps2 is not None
            acc = [max(-a_lim[i], min(a_lim[i], sp.accel_mps2[i])) for i in range(3)]
        vel = tuple(r.velocity_mps[i] + acc[i] * dt for i in range(3))
        pos = tuple(r.position_m[i] + 0.5 * (r.velocity_mps[i] + vel[i]) * dt for i in range(3))
        rate = sp.yaw_rate_radps or 0.0
        yaw = sp.yaw_rad if sp.yaw_rad is not None else r.yaw_rad + rate * dt
        return Reference(pos, vel, tuple(acc), yaw_rad=yaw, yaw_rate_radps=rate)  # type: ignore[arg-type]


def _moved(a: tuple[Vec3, float], b: tuple[Vec3, float]) -> bool:
    return math.dist(a[0], b[0]) > 0.02 or abs(math.remainder(a[1] - b[1], 2 * math.pi)) > 0.01
