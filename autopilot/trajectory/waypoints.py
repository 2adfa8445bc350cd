"""A smooth path through waypoints: one minimum-jerk quintic per segment and axis.

Each segment's quintic is the minimum-jerk curve for its boundary conditions (position,
velocity, acceleration at both ends). Interior velocities are the Catmull-Rom choice
(p[i+1] - p[i-1]) / (T[i-1] + T[i]), accelerations at the waypoints are zero, the path starts
and ends at rest; so position, velocity and acceleration are continuous (jerk is not).
Segment times come from the distance at `speed_mps`, never shorter than `min_segment_s`.
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from autopilot.types import Reference, Vec3

Quintic = tuple[float, float, float, float, float, float]


def quintic_coeffs(
    p0: float, v0: float, a0: float, p1: float, v1: float, a1: float, T: float
) -> Quintic:
    """c0..c5 of p(t) = sum c_k t^k on [0, T] meeting the six boundary conditions."""
    T2, T3 = T * T, T * T * T
    dp = p1 - p0 - v0 * T - 0.5 * a0 * T2
    dv = v1 - v0 - a0 * T
    da = a1 - a0
    c3 = (10.0 * dp - 4.0 * dv * T + 0.5 * da * T2) / T3
    c4 = (-15.0 * dp + 7.0 * dv * T - da * T2) / (T3 * T)
    c5 = (6.0 * dp - 3.0 * dv * T + 0.5 * da * T2) / (T3 * T2)
    return (p0, v0, 0.5 * a0, c3, c4, c5)


def quintic_eval(c: Quintic, t: float) -> tuple[float, float, float, float]:
    """(p, p', p'', p''') of the quintic at t."""
    c0, c1, c2, c3, c4, c5 = c
    return (
        c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5)))),
        c1 + t * (2 * c2 + t * (3 * c3 + t * (4 * c4 + t * 5 * c5))),
        2 * c2 + t * (6 * c3 + t * (12 * c4 + t * 20 * c5)),
        6 * c3 + t * (24 * c4 + t * 60 * c5),
    )


@dataclass(frozen=True)
class Waypoints:
    points_m: tuple[Vec3, ...] = ((0.0, 0.0, 1.0), (1.0, 0.0, 1.0), (1.0, 1.0, 1.5))
    speed_mps: float = 0.5
    min_segment_s: float = 1.0
    yaw_rad: float = 0.0
    times_s: tuple[float, ...] = field(init=False)
    _coeffs: tuple[tuple[Quintic, Quintic, Quintic], ...] = field(init=False)

    def __post_init__(self) -> None:
        pts = tuple(tuple(float(c) for c in p) for p in self.points_m)
        if len(pts) < 2 or any(len(p) != 3 for p in pts):
            raise ValueError("waypoints need at least two points of 3 coordinates")
        if not all(math.isfinite(c) for p in pts for c in p):
            raise ValueError("waypoints must be finite")
        if not (self.speed_mps > 0.0 and self.min_segment_s > 0.0):
            raise ValueError("speed_mps and min_segment_s must be positive")
        durs = [
            max(math.dist(a, b) / self.speed_mps, self.min_segment_s)
            for a, b in itertools.pairwise(pts)
        ]
        n = len(pts)
        vel = [[0.0, 0.0, 0.0] for _ in range(n)]
        for i in range(1, n - 1):
            T = durs[i - 1] + durs[i]
            vel[i] = [(pts[i + 1][k] - pts[i - 1][k]) / T for k in range(3)]
        coeffs = []
        for i in range(n - 1):
            coeffs.append(
                tuple(
                    quintic_coeffs(
                        pts[i][k], vel[i][k], 0.0, pts[i + 1][k], vel[i + 1][k], 0.0, durs[i]
                    )
                    for k in range(3)
                )
            )
        times = [0.0]
        for d in durs:
            times.append(times[-1] + d)
        object.__setattr__(self, "points_m", pts)
        object.__setattr__(self, "times_s", tuple(times))
        object.__setattr__(self, "_coeffs", tuple(coeffs))

    @property
    def duration_s(self) -> float:
        return self.times_s[-1]

    def sample(self, t_s: float) -> Reference:
        if t_s >= self.times_s[-1]:
            return Reference(position_m=self.points_m[-1], yaw_rad=self.yaw_rad)
        t = max(t_s, 0.0)
        i = min(bisect.bisect_right(self.times_s, t) - 1, len(self._coeffs) - 1)
        tau = t - self.times_s[i]
        ev = [quintic_eval(c, tau) for c in self._coeffs[i]]
        return Reference(
            (ev[0][0], ev[1][0], ev[2][0]),
            (ev[0][1], ev[1][1], ev[2][1]),
            (ev[0][2], ev[1][2], ev[2][2]),
            (ev[0][3], ev[1][3], ev[2][3]),
            self.yaw_rad,
        )


def make_waypoints(points_m: Sequence[Sequence[float]], **kw: float) -> Waypoints:
    return Waypoints(tuple(tuple(float(c) for c in p) for p in points_m), **kw)  # type: ignore[arg-type]
