"""Shared control math: sig powers, saturation, thrust/attitude extraction, command filter.

Plain Python floats and the math module only: these run every control period.
Frames: world ENU (z up), body FLU, Euler ZYX (phi, theta, psi) as in `quadsil.frames`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.types import Inputs, Vec3


def sig(x: float, a: float) -> float:
    """sig^a(x) = |x|^a sign(x): the paper's fractional power e^{2Va-1}, elementwise."""
    if x >= 0.0:
        return x**a
    return -((-x) ** a)


def sig_deriv(x: float, a: float, eps: float) -> float:
    """d/dx sig^a(x) = a |x|^(a-1), regularised to a (x^2 + eps^2)^((a-1)/2).

    The exact derivative is singular at x = 0 for a < 1; the regularised one is bounded by
    a eps^(a-1) and equals the exact one to relative error (eps/x)^2 (a-1)/2 for |x| >> eps.
    """
    return a * (x * x + eps * eps) ** (0.5 * (a - 1.0))


def clamp(x: float, lo: float, hi: float) -> float:
    """x limited to [lo, hi]."""
    return lo if x < lo else hi if x > hi else x


def saturate_inputs(
    u: Inputs, thrust_min_n: float, thrust_max_n: float, moment_max: float
) -> Inputs:
    """The actuator limits: thrust in [min, max] N, |u2|, |u3|, |u4| <= moment_max."""
    return (
        clamp(u[0], thrust_min_n, thrust_max_n),
        clamp(u[1], -moment_max, moment_max),
        clamp(u[2], -moment_max, moment_max),
        clamp(u[3], -moment_max, moment_max),
    )


def thrust_axis(phi: float, theta: float, psi: float) -> Vec3:
    """R_b^e e3: the body z axis (thrust direction) in world ENU."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return (cp * st * cf + sp * sf, sp * st * cf - cp * sf, ct * cf)


def thrust_attitude_from_accel(
    ua_x: float,
    ua_y: float,
    ua_z: float,
    psi_rad: float,
    mass_kg: float,
    ua_z_min_mps2: float,
    tilt_max_rad: float = 0.0,
) -> tuple[float, float, float, float, float, float]:
    """Desired specific thrust vector U_a (world ENU, m/s^2, gravity already added) ->
    (u1 thrust N, phi_d rad, theta_d rad, and the U_a actually used: x, y, z).

    u1 = m ||U_a||, phi_d = asin((Ua_x s_psi - Ua_y c_psi)/||U_a||),
    theta_d = atan2(Ua_x c_psi + Ua_y s_psi, Ua_z), with psi = psi_d so that
    R(phi_d, theta_d, psi_d) e3 is parallel to U_a. Ua_z is kept above `ua_z_min_mps2` (a
    thrust vector pointing down cannot be produced by a fixed-pitch rotor). If
    `tilt_max_rad` > 0 the horizontal part is scaled down so that the tilt stays below it
    (an addition to the paper, off by default).
    """
    if ua_z < ua_z_min_mps2:
        ua_z = ua_z_min_mps2
    if tilt_max_rad > 0.0:
        h = math.sqrt(ua_x * ua_x + ua_y * ua_y)
        hmax = ua_z * math.tan(tilt_max_rad)
        if h > hmax:
            s = hmax / h
            ua_x *= s
            ua_y *= s
    n = math.sqrt(ua_x * ua_x + ua_y * ua_y + ua_z * ua_z)
    cp, sp = math.cos(psi_rad), math.sin(psi_rad)
    phi_d = math.asin(clamp((ua_x * sp - ua_y * cp) / n, -1.0, 1.0))
    theta_d = math.atan2(ua_x * cp + ua_y * sp, ua_z)
    return mass_kg * n, phi_d, theta_d, ua_x, ua_y, ua_z


@dataclass(slots=True)
class CommandFilter:
    """Second-order command filter x'' = wn^2 (u - x) - 2 zeta wn x', one per channel.

    Gives the filtered command and its first and second derivatives, so that derivatives of
    the controller's own outputs (phi_d, theta_d) need no numerical differentiation. Advanced
    by the exact zero-order-hold discretisation (stable and exact for any dt).
    """

    omega_n_radps: float = 50.0
    zeta: float = 1.0
    x: float = 0.0
    v: float = 0.0
    started: bool = False
    _dt: float = -1.0
    _a11: float = 1.0
    _a12: float = 0.0
    _a21: float = 0.0
    _a22: float = 1.0

    def reset(self) -> None:
        self.x, self.v, self.started, self._dt = 0.0, 0.0, False, -1.0

    def output(self, u: float) -> tuple[float, float, float]:
        """(x, x_dot, x_ddot) now, for the raw command u (the first call starts at u, at rest)."""
        if not self.started:
            self.x, self.v, self.started = u, 0.0, True
        w = self.omega_n_radps
        return self.x, self.v, w * w * (u - self.x) - 2.0 * self.zeta * w * self.v

    def advance(self, u: float, dt_s: float) -> None:
        """Move the state dt_s ahead with u held constant."""
        if dt_s != self._dt:
            self._a11, self._a12, self._a21, self._a22 = _expm2(
                0.0,
                dt_s,
                -(self.omega_n_radps**2) * dt_s,
                -2.0 * self.zeta * self.omega_n_radps * dt_s,
            )
            self._dt = dt_s
        ex = self.x - u
        v = self.v
        self.x = u + self._a11 * ex + self._a12 * v
        self.v = self._a21 * ex + self._a22 * v


def _expm2(a: float, b: float, c: float, d: float) -> tuple[float, float, float, float]:
    """exp([[a, b], [c, d]]) by scaling and squaring of a Taylor series (setup only)."""
    nrm = max(abs(a) + abs(b), abs(c) + abs(d))
    k = 0
    while nrm > 0.5:
        nrm *= 0.5
        k += 1
    s = 2.0**-k
    a, b, c, d = a * s, b * s, c * s, d * s
    # Taylor to order 12: the error is far below double precision for a norm <= 0.5
    ra, rb, rc, rd = 1.0, 0.0, 0.0, 1.0
    ta, tb, tc, td = 1.0, 0.0, 0.0, 1.0
    for n in range(1, 13):
        ta, tb, tc, td = (
            (ta * a + tb * c) / n,
            (ta * b + tb * d) / n,
            (tc * a + td * c) / n,
            (tc * b + td * d) / n,
        )
        ra, rb, rc, rd = ra + ta, rb + tb, rc + tc, rd + td
    for _ in range(k):
        ra, rb, rc, rd = ra * ra + rb * rc, ra * rb + rb * rd, rc * ra + rd * rc, rc * rb + rd * rd
    return ra, rb, rc, rd


def gyroscopic_accel(om: Vec3, inertia_kgm2: Vec3) -> Vec3:
    """J^-1 (Omega x J Omega) for a diagonal J (rad/s^2); zero when J is isotropic."""
    J0, J1, J2 = inertia_kgm2
    return (
        (om[1] * om[2] * (J2 - J1)) / J0,
        (om[2] * om[0] * (J0 - J2)) / J1,
        (om[0] * om[1] * (J1 - J0)) / J2,
    )


def moments_from_angular_accel(
    acc: Vec3, om: Vec3, inertia_kgm2: Vec3, arm_m: float
) -> tuple[float, float, float]:
    """Sigma = L^-1 (J acc + Omega x J Omega): the moments (paper units, L = diag(l, l, 1))
    that give Omega_dot = acc in the nominal model
    Omega_dot = J^-1 L Sigma - J^-1 Omega x J Omega."""
    gx, gy, gz = gyroscopic_accel(om, inertia_kgm2)
    J0, J1, J2 = inertia_kgm2
    return (J0 * (acc[0] + gx) / arm_m, J1 * (acc[1] + gy) / arm_m, J2 * (acc[2] + gz))


class AttitudeReference:
    """phi_d, theta_d from the position loop through two command filters, psi_d from the
    reference: eta_d and its first two derivatives (rad, rad/s, rad/s^2)."""

    __slots__ = ("phi", "theta")

    def __init__(self, omega_n_radps: float, zeta: float) -> None:
        self.phi = CommandFilter(omega_n_radps, zeta)
        self.theta = CommandFilter(omega_n_radps, zeta)

    def reset(self) -> None:
        self.phi.reset()
        self.theta.reset()

    def sample(
        self, phi_raw: float, theta_raw: float, yaw: float, yaw_rate: float, yaw_accel: float
    ) -> tuple[Vec3, Vec3, Vec3]:
        p0, p1, p2 = self.phi.output(phi_raw)
        t0, t1, t2 = self.theta.output(theta_raw)
        return (p0, t0, yaw), (p1, t1, yaw_rate), (p2, t2, yaw_accel)

    def advance(self, phi_raw: float, theta_raw: float, dt_s: float) -> None:
        self.phi.advance(phi_raw, dt_s)
        self.theta.advance(theta_raw, dt_s)
