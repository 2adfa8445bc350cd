"""Attitude filter in plain floats: a Mahony-type complementary filter on the quaternion.

Frames: q = (w, x, y, z) rotates body FRD into world NED. Corrections are kept as world-frame
rotation vectors eps (rad) and applied as a body rate R^T (k eps), so the tilt part (from the
accelerometer, optionally GPS-aided) and the heading part (from the magnetometer, about the
world down axis only) never disturb each other. Gyro bias is the integral of the correction.

Rotating A toward B: R <- Exp(eps) R with eps = A x B / (|A| |B|) (right-hand rule), which in
the body frame is the rate R^T eps.
"""

from __future__ import annotations

import math

from quadsil.frames import Quat, euler_to_quat, wrap_pi

# the gyro bias learns only while the corrections are small: a large error (alignment, a
# wrong start) is an attitude error, and integrating it would wind the bias up
BIAS_LEARN_MAX_ERR_RAD = 0.05


def rotmat(q: Quat) -> tuple[float, ...]:
    """Row-major R (9 floats) of a unit quaternion, body -> world."""
    w, x, y, z = q
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return (
        1.0 - 2.0 * (yy + zz),
        2.0 * (xy - wz),
        2.0 * (xz + wy),
        2.0 * (xy + wz),
        1.0 - 2.0 * (xx + zz),
        2.0 * (yz - wx),
        2.0 * (xz - wy),
        2.0 * (yz + wx),
        1.0 - 2.0 * (xx + yy),
    )


def unit_cross(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, ...]:
    """a x b / (|a| |b|): the small rotation (rad) taking direction a toward b."""
    na = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    nb = math.sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2])
    if not (na > 1e-9 and nb > 1e-9):
        return (0.0, 0.0, 0.0)
    s = 1.0 / (na * nb)
    return (
        (a[1] * b[2] - a[2] * b[1]) * s,
        (a[2] * b[0] - a[0] * b[2]) * s,
        (a[0] * b[1] - a[1] * b[0]) * s,
    )


def align(
    accel_frd: tuple[float, float, float], mag_frd: tuple[float, float, float], decl_rad: float
) -> Quat:
    """Attitude at rest from gravity (roll, pitch) and the tilt-compensated magnetometer (yaw)."""
    fx, fy, fz = accel_frd
    roll = math.atan2(-fy, -fz)
    pitch = math.atan2(fx, math.sqrt(fy * fy + fz * fz))
    q0 = euler_to_quat(roll, pitch, 0.0)
    r = rotmat(q0)
    mx, my, mz = mag_frd
    mn = r[0] * mx + r[1] * my + r[2] * mz
    me = r[3] * mx + r[4] * my + r[5] * mz
    yaw = wrap_pi(decl_rad - math.atan2(me, mn)) if math.hypot(mn, me) > 1e-9 else 0.0
    return euler_to_quat(roll, pitch, yaw)


class AttitudeFilter:
    """Complementary filter state. Call `propagate` once per IMU sample; set the held
    corrections with `set_tilt_error` / `set_heading_error` when their sensors update."""

    __slots__ = (
        "bias",
        "eps_heading",
        "eps_tilt",
        "gain_factor",
        "ki",
        "kp",
        "kp_mag",
        "max_bias",
        "q",
        "r",
        "tilt_kp_max",
    )

    def __init__(self, kp: float, ki: float, kp_mag: float, max_bias: float):
        self.kp, self.ki, self.kp_mag, self.max_bias = kp, ki, kp_mag, max_bias
        self.gain_factor = 1.0
        self.tilt_kp_max = math.inf  # cap on the tilt gain, rad/s per rad (delayed references)
        self.reset((1.0, 0.0, 0.0, 0.0))

    def reset(self, q: Quat, keep_bias: bool = False) -> None:
        n = math.sqrt(sum(c * c for c in q))
        self.q = (q[0] / n, q[1] / n, q[2] / n, q[3] / n)
        self.r = rotmat(self.q)
        if not keep_bias:
            self.bias = (0.0, 0.0, 0.0)
        self.eps_tilt = (0.0, 0.0, 0.0)
        self.eps_heading = 0.0

    def set_tilt_error(self, a_world: tuple[float, ...], b_world: tuple[float, ...]) -> float:
        """Hold the tilt correction rotating estimated specific-force direction a_world onto the
        reference b_world (both world NED). Only roll/pitch: the world-down part is dropped.
        Returns the tilt error magnitude (rad)."""
        ex, ey, _ = unit_cross(a_world, b_world)  # type: ignore[arg-type]
        self.eps_tilt = (ex, ey, 0.0)
        return math.sqrt(ex * ex + ey * ey)

    def set_heading_error(self, mag_frd: tuple[float, float, float], decl_rad: float) -> float:
        """Hold the heading correction from the magnetometer (body FRD). Returns it (rad)."""
        r = self.r
        mx, my, mz = mag_frd
        mn = r[0] * mx + r[1] * my + r[2] * mz
        me = r[3] * mx + r[4] * my + r[5] * mz
        if mn * mn + me * me < 1e-12:
            self.eps_heading = 0.0
        else:
            self.eps_heading = wrap_pi(decl_rad - math.atan2(me, mn))
        return self.eps_heading

    def propagate(self, gyro_frd: tuple[float, float, float], dt: float) -> tuple[float, ...]:
        """One step: integrate gyro - bias + correction. Returns the bias-corrected body rate."""
        r = self.r
        g = self.gain_factor
        kp, kh = min(self.kp * g, self.tilt_kp_max), self.kp_mag * g
        ex = kp * self.eps_tilt[0]
        ey = kp * self.eps_tilt[1]
        ez = kh * self.eps_heading
        # world -> body: R^T e
        cx = r[0] * ex + r[3] * ey + r[6] * ez
        cy = r[1] * ex + r[4] * ey + r[7] * ez
        cz = r[2] * ex + r[5] * ey + r[8] * ez
        bx, by, bz = self.bias
        et, eh = self.eps_tilt, self.eps_heading
        small = max(abs(et[0]), abs(et[1]), abs(eh)) < BIAS_LEARN_MAX_ERR_RAD
        if self.ki > 0.0 and g == 1.0 and small:  # not during the fast alignment either
            # the bias integrates the (unit-gain) error; rates here are kp*eps, so divide out kp
            ki = self.ki * dt / max(self.kp, 1e-9)
            m = self.max_bias
            bx = max(-m, min(m, bx - ki * cx))
            by = max(-m, min(m, by - ki * cy))
            bz = max(-m, min(m, bz - ki * cz))
            self.bias = (bx, by, bz)
        wx = gyro_frd[0] - bx
        wy = gyro_frd[1] - by
        wz = gyro_frd[2] - bz
        ux, uy, uz = wx + cx, wy + cy, wz + cz
        qw, qx, qy, qz = self.q
        h = 0.5 * dt
        nw = qw - h * (qx * ux + qy * uy + qz * uz)
        nx = qx + h * (qw * ux + qy * uz - qz * uy)
        ny = qy + h * (qw * uy - qx * uz + qz * ux)
        nz = qz + h * (qw * uz + qx * uy - qy * ux)
        n = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        self.q = (nw * n, nx * n, ny * n, nz * n)
        self.r = rotmat(self.q)
        return (wx, wy, wz)
