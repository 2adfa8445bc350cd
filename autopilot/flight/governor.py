"""Reference governor: turns setpoint jumps into references the vehicle can follow.

A new target position (or yaw) never reaches the controller as a step. From the reference's
current position, velocity and acceleration we plan a minimum-jerk (quintic) segment to the
target at rest, and stretch its duration until its peak speed and acceleration stay within the
limits (horizontal, up, down separately). Time-scaling, in other words: the path is a quintic,
its duration is what the thrust limit allows. Up-acceleration matters most: the paper's vehicle
has only 1.44 m/s^2 of upward authority at 9 N.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.trajectory.waypoints import quintic_coeffs, quintic_eval
from autopilot.types import Reference, Vec3


@dataclass(frozen=True)
class Limits:
    speed_xy_mps: float
    speed_up_mps: float
    speed_down_mps: float
    accel_xy_mps2: float
    accel_up_mps2: float
    accel_down_mps2: float
    yaw_rate_radps: float = math.radians(60.0)
    yaw_accel_radps2: float = math.radians(120.0)


class Segment:
    """A quintic from a reference state to a target at rest, within limits."""

    _SAMPLES = 24

    def __init__(self, start: Reference, target_m: Vec3, target_yaw_rad: float, lim: Limits):
        dyaw = math.remainder(target_yaw_rad - start.yaw_rad, 2 * math.pi)
        yaw_goal = start.yaw_rad + dyaw
        # Rest-to-rest quintic: peak speed 1.875 d/T, peak accel 5.7735 d/T^2; start from that.
        dz = target_m[2] - start.position_m[2]
        dxy = math.hypot(target_m[0] - start.position_m[0], target_m[1] - start.position_m[1])
        vz, az = (
            (lim.speed_up_mps, lim.accel_up_mps2)
            if dz > 0
            else (
                lim.speed_down_mps,
                lim.accel_down_mps2,
            )
        )
        T = max(
            0.2,
            1.875 * dxy / lim.speed_xy_mps,
            math.sqrt(5.7735 * dxy / lim.accel_xy_mps2),
            1.875 * abs(dz) / vz,
            math.sqrt(5.7735 * abs(dz) / az),
            1.875 * abs(dyaw) / lim.yaw_rate_radps,
            math.sqrt(5.7735 * abs(dyaw) / lim.yaw_accel_radps2),
        )
        self.t0 = 0.0
        for _ in range(30):  # a moving start can need longer; stretch until within limits
            self._plan(start, target_m, yaw_goal, T)
            if self._within(lim):
                break
            T *= 1.15
        self.duration_s = T

    def _plan(self, s: Reference, target: Vec3, yaw_goal: float, T: float) -> None:
        self.T = T
        self.axes = [
            quintic_coeffs(s.position_m[i], s.velocity_mps[i], s.accel_mps2[i], target[i], 0, 0, T)
            for i in range(3)
        ]
        self.yaw = quintic_coeffs(
            s.yaw_rad, s.yaw_rate_radps, s.yaw_accel_radps2, yaw_goal, 0, 0, T
        )

    def _within(self, lim: Limits) -> bool:
        tol = 1.05
        for k in range(self._SAMPLES + 1):
            t = self.T * k / self._SAMPLES
            ex, ey, ez = (quintic_eval(c, t) for c in self.axes)
            if math.hypot(ex[1], ey[1]) > lim.speed_xy_mps * tol:
                return False
            if math.hypot(ex[2], ey[2]) > lim.accel_xy_mps2 * tol:
                return False
            if ez[1] > lim.speed_up_mps * tol or -ez[1] > lim.speed_down_mps * tol:
                return False
            if ez[2] > lim.accel_up_mps2 * tol or -ez[2] > lim.accel_down_mps2 * tol:
                return False
        return True

    def sample(self, t: float) -> Reference:
        """Reference at time t since the segment began (held at the target after the end)."""
        t = min(max(t, 0.0), self.T)
        ex, ey, ez = (quintic_eval(c, t) for c in self.axes)
        yw = quintic_eval(self.yaw, t)
        return Reference(
            position_m=(ex[0], ey[0], ez[0]),
            velocity_mps=(ex[1], ey[1], ez[1]),
            accel_mps2=(ex[2], ey[2], ez[2]),
            jerk_mps3=(ex[3], ey[3], ez[3]),
            yaw_rad=yw[0],
            yaw_rate_radps=yw[1],
            yaw_accel_radps2=yw[2],
        )

    def done(self, t: float) -> bool:
        return t >= self.T
