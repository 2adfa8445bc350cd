"""Reference trajectories as closed-form functions of time with analytic derivatives.

Every class has `duration_s` and `sample(t_s) -> Reference` (position, velocity,
acceleration, jerk, yaw and its two derivatives; world ENU, z up, yaw about z from east).
Periodic shapes (paper, circle, helix, figure8) continue their formula past `duration_s`
(its nominal length); finite ones (hover, step, line, waypoints) hold their end point at rest.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from autopilot.types import Reference, Vec3


def _v3(v: Sequence[float], what: str) -> Vec3:
    if len(v) != 3:
        raise ValueError(f"{what} needs 3 values, got {len(v)}")
    out = (float(v[0]), float(v[1]), float(v[2]))
    if not all(math.isfinite(c) for c in out):
        raise ValueError(f"{what} must be finite, got {out}")
    return out


def _positive(x: float, what: str) -> float:
    x = float(x)
    if not (math.isfinite(x) and x > 0.0):
        raise ValueError(f"{what} must be a positive number, got {x!r}")
    return x


def tangent_yaw(v: Vec3, a: Vec3, j: Vec3, fallback: float = 0.0) -> tuple[float, float, float]:
    """Yaw along the horizontal velocity, psi = atan2(vy, vx), with its two derivatives."""
    d = v[0] * v[0] + v[1] * v[1]
    if d < 1e-12:
        return fallback, 0.0, 0.0
    n = v[0] * a[1] - v[1] * a[0]
    n_dot = v[0] * j[1] - v[1] * j[0]
    d_dot = 2.0 * (v[0] * a[0] + v[1] * a[1])
    return math.atan2(v[1], v[0]), n / d, (n_dot * d - n * d_dot) / (d * d)


@dataclass(frozen=True)
class PaperTrajectory:
    """The paper's reference: xi_d = [sin t, cos t, -0.3 t] (z up: a descent), psi_d = 60 deg."""

    duration_s: float = 20.0
    yaw_rad: float = math.radians(60.0)

    def sample(self, t_s: float) -> Reference:
        s, c = math.sin(t_s), math.cos(t_s)
        return Reference(
            (s, c, -0.3 * t_s), (c, -s, -0.3), (-s, -c, 0.0), (-c, s, 0.0), self.yaw_rad, 0.0, 0.0
        )


@dataclass(frozen=True)
class Hover:
    """Hold a point at rest."""

    position_m: Vec3 = (0.0, 0.0, 1.0)
    yaw_rad: float = 0.0
    duration_s: float = 10.0

    def sample(self, t_s: float) -> Reference:
        return Reference(position_m=self.position_m, yaw_rad=self.yaw_rad)


@dataclass(frozen=True)
class Step:
    """A position step at t_step_s (a true jump: for step-response studies, derivatives 0)."""

    start_m: Vec3 = (0.0, 0.0, 1.0)
    end_m: Vec3 = (1.0, 0.0, 1.0)
    t_step_s: float = 1.0
    yaw_rad: float = 0.0
    duration_s: float = 10.0

    def sample(self, t_s: float) -> Reference:
        p = self.start_m if t_s < self.t_step_s else self.end_m
        return Reference(position_m=p, yaw_rad=self.yaw_rad)


def min_jerk_blend(tau: float) -> tuple[float, float, float, float]:
    """s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 on [0, 1] and its derivatives d/dtau (1..3)."""
    if tau <= 0.0:
        return 0.0, 0.0, 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0, 0.0, 0.0
    t2 = tau * tau
    return (
        t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2),
        t2 * (30.0 - 60.0 * tau + 30.0 * t2),
        tau * (60.0 - 180.0 * tau + 120.0 * t2),
        60.0 - 360.0 * tau + 360.0 * t2,
    )


@dataclass(frozen=True)
class Line:
    """Rest-to-rest straight line with a minimum-jerk time law over duration_s."""

    start_m: Vec3 = (0.0, 0.0, 1.0)
    end_m: Vec3 = (2.0, 0.0, 1.0)
    duration_s: float = 5.0
    yaw_rad: float = 0.0

    def sample(self, t_s: float) -> Reference:
        T = self.duration_s
        s, s1, s2, s3 = min_jerk_blend(t_s / T)
        p0, p1 = self.start_m, self.end_m
        d = (p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2])
        return Reference(
            tuple(p0[i] + s * d[i] for i in range(3)),  # type: ignore[arg-type]
            tuple(s1 / T * d[i] for i in range(3)),  # type: ignore[arg-type]
            tuple(s2 / T**2 * d[i] for i in range(3)),  # type: ignore[arg-type]
            tuple(s3 / T**3 * d[i] for i in range(3)),  # type: ignore[arg-type]
            self.yaw_rad,
        )


@dataclass(frozen=True)
class Helix:
    """Circle of radius_m about center_m at omega_radps (counter-clockwise seen from above),
    climbing at climb_mps (0: a flat circle). yaw: fixed yaw_rad or along the velocity."""

    radius_m: float = 1.0
    omega_radps: float = 0.5
    center_m: Vec3 = (0.0, 0.0, 1.0)
    climb_mps: float = 0.1
    phase_rad: float = 0.0
    yaw_mode: str = "fixed"  # "fixed" | "tangent"
    yaw_rad: float = 0.0
    duration_s: float = 20.0

    def sample(self, t_s: float) -> Reference:
        r, w, c = self.radius_m, self.omega_radps, self.center_m
        th = w * t_s + self.phase_rad
        co, si = math.cos(th), math.sin(th)
        p = (c[0] + r * co, c[1] + r * si, c[2] + self.climb_mps * t_s)
        v = (-r * w * si, r * w * co, self.climb_mps)
        a = (-r * w * w * co, -r * w * w * si, 0.0)
        j = (r * w**3 * si, -r * w**3 * co, 0.0)
        if self.yaw_mode == "tangent":
            y, yd, ydd = tangent_yaw(v, a, j, self.yaw_rad)
        else:
            y, yd, ydd = self.yaw_rad, 0.0, 0.0
        return Reference(p, v, a, j, y, yd, ydd)


def Circle(
    radius_m: float = 1.0,
    omega_radps: float = 0.5,
    center_m: Vec3 = (0.0, 0.0, 1.0),
    phase_rad: float = 0.0,
    yaw_mode: str = "fixed",
    yaw_rad: float = 0.0,
    duration_s: float = 20.0,
) -> Helix:
    """A flat circle: a helix that does not climb."""
    return Helix(radius_m, omega_radps, center_m, 0.0, phase_rad, yaw_mode, yaw_rad, duration_s)


@dataclass(frozen=True)
class Figure8:
    """Lissajous figure-eight: x = a sin(w t), y = (b/2) sin(2 w t) about center_m."""

    a_m: float = 1.0
    b_m: float = 1.0
    omega_radps: float = 0.5
    center_m: Vec3 = (0.0, 0.0, 1.0)
    yaw_mode: str = "fixed"
    yaw_rad: float = 0.0
    duration_s: float = 2.0 * math.pi / 0.5  # one lap at the default omega

    def sample(self, t_s: float) -> Reference:
        a, b, w, c = self.a_m, 0.5 * self.b_m, self.omega_radps, self.center_m
        s1, c1 = math.sin(w * t_s), math.cos(w * t_s)
        s2, c2 = math.sin(2 * w * t_s), math.cos(2 * w * t_s)
        p = (c[0] + a * s1, c[1] + b * s2, c[2])
        v = (a * w * c1, 2 * b * w * c2, 0.0)
        acc = (-a * w * w * s1, -4 * b * w * w * s2, 0.0)
        j = (-a * w**3 * c1, -8 * b * w**3 * c2, 0.0)
        if self.yaw_mode == "tangent":
            y, yd, ydd = tangent_yaw(v, acc, j, self.yaw_rad)
        else:
            y, yd, ydd = self.yaw_rad, 0.0, 0.0
        return Reference(p, v, acc, j, y, yd, ydd)
