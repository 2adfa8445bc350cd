"""The paper's quadrotor model as pure functions of plain floats (the per-step hot path).

State s, a 12-tuple, internal frame (world ENU, z up; body FLU):
    (x, y, z,  vx, vy, vz,  phi, theta, psi,  w1, w2, w3)
     xi (m)    beta (m/s)   eta (rad, ZYX)    Omega (rad/s)
Inputs u = (u1 thrust N, u2, u3, u4); torque L Sigma = (l u2, l u3, u4), body FLU.

kinematics "paper" (the paper, literally):
    xi_dot    = beta
    beta_dot  = R(eta) e3 u1 / m - g e3 + Delta(xi) + D_t
    eta_dot   = Omega
    Omega_dot = J^-1 L Sigma - J^-1 (Omega x J Omega) + Delta(eta) + D_tau
with Delta(xi) = k_d xi / m and Delta(eta) = k_eta eta / J (elementwise).
kinematics "rigid_body" (`simplant.rigid_body`): Omega is the body rate and
eta_dot = W(eta) Omega; everything else is the same.

D_t and D_tau are arguments (the caller evaluates them at the substep's time), so these
functions stay pure and the integrator decides where in time to sample them.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from simplant.model_params import (  # noqa: F401  (re-exported: simplant.model.X stays valid)
    ZERO3,
    DisturbanceFn,
    Inputs,
    ModelParams,
    State,
    Vec3,
    disturbance_samples,
    make_params,
)
from simplant.rigid_body import derivative_rigid_body
from simplant.rk4_paper import make_rk4_paper

_sin, _cos = math.sin, math.cos


def thrust_axis(phi: float, theta: float, psi: float) -> Vec3:
    """R(eta) e3: the body z axis in world ENU (third column of `quadsil.frames.rotmat_internal`,
    written out here because it is on the hot path; a test checks the two agree)."""
    cf, sf = _cos(phi), _sin(phi)
    ct, st = _cos(theta), _sin(theta)
    cp, sp = _cos(psi), _sin(psi)
    return (cp * st * cf + sp * sf, sp * st * cf - cp * sf, ct * cf)


def uncertainty_terms(s: State, p: ModelParams) -> tuple[Vec3, Vec3]:
    """(Delta(xi) m/s^2, Delta(eta) rad/s^2) at state s."""
    return (
        (p.kd_x * s[0], p.kd_y * s[1], p.kd_z * s[2]),
        (p.keta_x * s[6], p.keta_y * s[7], p.keta_z * s[8]),
    )


def derivative_paper(s: State, u: Inputs, p: ModelParams, d_t: Vec3, d_tau: Vec3) -> State:
    """s_dot of the paper's model (eta_dot = Omega). u is the applied (saturated) input."""
    x, y, z, vx, vy, vz, phi, th, psi, w1, w2, w3 = s
    cf, sf = _cos(phi), _sin(phi)
    ct, st = _cos(th), _sin(th)
    cp, sp = _cos(psi), _sin(psi)
    a = u[0] / p.mass_kg
    ax = a * (cp * st * cf + sp * sf) + p.kd_x * x + d_t[0]
    ay = a * (sp * st * cf - cp * sf) + p.kd_y * y + d_t[1]
    az = a * ct * cf - p.gravity_mps2 + p.kd_z * z + d_t[2]
    jx, jy, jz = p.jx, p.jy, p.jz
    l = p.arm_length_m
    # Omega x (J Omega); zero for the paper's isotropic J, kept for general J.
    cx = (jz - jy) * w2 * w3
    cy = (jx - jz) * w3 * w1
    cz = (jy - jx) * w1 * w2
    dw1 = (l * u[1] - cx) / jx + p.keta_x * phi + d_tau[0]
    dw2 = (l * u[2] - cy) / jy + p.keta_y * th + d_tau[1]
    dw3 = (u[3] - cz) / jz + p.keta_z * psi + d_tau[2]
    return (vx, vy, vz, ax, ay, az, w1, w2, w3, dw1, dw2, dw3)


def derivative(s: State, u: Inputs, p: ModelParams, d_t: Vec3, d_tau: Vec3) -> State:
    """s_dot for whichever kinematics `p` selects."""
    if p.rigid_body:
        return derivative_rigid_body(s, u, p, d_t, d_tau)
    return derivative_paper(s, u, p, d_t, d_tau)


def derivative_fn(p: ModelParams) -> Callable[[State, Inputs, ModelParams, Vec3, Vec3], State]:
    """The derivative function for `p` (resolve once, call many times)."""
    if p.rigid_body:
        return derivative_rigid_body
    return derivative_paper


def rk4_step(
    f: Callable[[State, Inputs, ModelParams, Vec3, Vec3], State],
    s: State,
    u: Inputs,
    p: ModelParams,
    t_s: float,
    h_s: float,
    dist: DisturbanceFn | None = None,
) -> State:
    """One classical RK4 step of length h_s from time t_s, input u held (ZOH).

    `dist(t)` gives (D_t, D_tau) at time t; it is sampled at t, t + h/2 (once, shared by
    k2 and k3) and t + h. None: no disturbance.
    """
    d0t, d0r, dmt, dmr, d1t, d1r = disturbance_samples(dist, t_s, h_s)
    # Written out per component: list comprehensions over zip() cost ~3 us more per step.
    hh = 0.5 * h_s
    s0, s1, s2, s3, s4, s5, s6, s7, s8, s9, s10, s11 = s
    k1 = f(s, u, p, d0t, d0r)
    a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11 = k1
    k2 = f(
        (
            s0 + hh * a0, s1 + hh * a1, s2 + hh * a2, s3 + hh * a3,
            s4 + hh * a4, s5 + hh * a5, s6 + hh * a6, s7 + hh * a7,
            s8 + hh * a8, s9 + hh * a9, s10 + hh * a10, s11 + hh * a11,
        ),
        u, p, dmt, dmr,
    )  # fmt: skip
    b0, b1, b2, b3, b4, b5, b6, b7, b8, b9, b10, b11 = k2
    k3 = f(
        (
            s0 + hh * b0, s1 + hh * b1, s2 + hh * b2, s3 + hh * b3,
            s4 + hh * b4, s5 + hh * b5, s6 + hh * b6, s7 + hh * b7,
            s8 + hh * b8, s9 + hh * b9, s10 + hh * b10, s11 + hh * b11,
        ),
        u, p, dmt, dmr,
    )  # fmt: skip
    c0, c1, c2, c3, c4, c5, c6, c7, c8, c9, c10, c11 = k3
    k4 = f(
        (
            s0 + h_s * c0, s1 + h_s * c1, s2 + h_s * c2, s3 + h_s * c3,
            s4 + h_s * c4, s5 + h_s * c5, s6 + h_s * c6, s7 + h_s * c7,
            s8 + h_s * c8, s9 + h_s * c9, s10 + h_s * c10, s11 + h_s * c11,
        ),
        u, p, d1t, d1r,
    )  # fmt: skip
    e0, e1, e2, e3, e4, e5, e6, e7, e8, e9, e10, e11 = k4
    h6 = h_s / 6.0
    return (
        s0 + h6 * (a0 + 2.0 * (b0 + c0) + e0),
        s1 + h6 * (a1 + 2.0 * (b1 + c1) + e1),
        s2 + h6 * (a2 + 2.0 * (b2 + c2) + e2),
        s3 + h6 * (a3 + 2.0 * (b3 + c3) + e3),
        s4 + h6 * (a4 + 2.0 * (b4 + c4) + e4),
        s5 + h6 * (a5 + 2.0 * (b5 + c5) + e5),
        s6 + h6 * (a6 + 2.0 * (b6 + c6) + e6),
        s7 + h6 * (a7 + 2.0 * (b7 + c7) + e7),
        s8 + h6 * (a8 + 2.0 * (b8 + c8) + e8),
        s9 + h6 * (a9 + 2.0 * (b9 + c9) + e9),
        s10 + h6 * (a10 + 2.0 * (b10 + c10) + e10),
        s11 + h6 * (a11 + 2.0 * (b11 + c11) + e11),
    )


def rk4_fn(p: ModelParams) -> Callable[[State, Inputs, float, float, DisturbanceFn | None], State]:
    """`rk4(s, u, t_s, h_s, dist)`: `rk4_step` with p's derivative bound; for the paper's
    kinematics the written-out `simplant.rk4_paper` (bit-identical, no call per stage)."""
    if not p.rigid_body:
        return make_rk4_paper(p)

    def rk4(s: State, u: Inputs, t_s: float, h_s: float, dist: DisturbanceFn | None) -> State:
        return rk4_step(derivative_rigid_body, s, u, p, t_s, h_s, dist)

    return rk4


def saturate(u: Inputs, thrust_max_n: float, moment_max: float) -> Inputs:
    """Actuator saturation: u1 in [0, thrust_max_n], |u2|, |u3|, |u4| <= moment_max.
    Non-finite entries count as 0 (the wire contract's rule)."""
    fin = math.isfinite
    u1, u2, u3, u4 = u  # written out: a generator here cost more than the clamps
    u1 = float(u1) if fin(u1) else 0.0
    u2 = float(u2) if fin(u2) else 0.0
    u3 = float(u3) if fin(u3) else 0.0
    u4 = float(u4) if fin(u4) else 0.0
    return (
        0.0 if u1 < 0.0 else thrust_max_n if u1 > thrust_max_n else u1,
        -moment_max if u2 < -moment_max else moment_max if u2 > moment_max else u2,
        -moment_max if u3 < -moment_max else moment_max if u3 > moment_max else u3,
        -moment_max if u4 < -moment_max else moment_max if u4 > moment_max else u4,
    )


def euler_kinematics(phi: float, theta: float) -> tuple[Vec3, Vec3, Vec3]:
    """W(eta): body rates (FLU) -> ZYX Euler rates, eta_dot = W omega_b (rows)."""
    cf, sf = _cos(phi), _sin(phi)
    ct, tt = _cos(theta), math.tan(theta)
    return ((1.0, sf * tt, cf * tt), (0.0, cf, -sf), (0.0, sf / ct, cf / ct))


def body_rates_from_euler_rates(phi: float, theta: float, eta_dot: Vec3) -> Vec3:
    """omega_b = W(eta)^-1 eta_dot (body FLU, rad/s); W^-1 is regular at every attitude."""
    cf, sf = _cos(phi), _sin(phi)
    ct, st = _cos(theta), _sin(theta)
    dphi, dth, dpsi = eta_dot
    return (dphi - st * dpsi, cf * dth + sf * ct * dpsi, -sf * dth + cf * ct * dpsi)


def euler_rates_from_body_rates(phi: float, theta: float, omega_b: Vec3) -> Vec3:
    """eta_dot = W(eta) omega_b (rad/s); singular at theta = +-90 deg (Assumption 4)."""
    cf, sf = _cos(phi), _sin(phi)
    ct, tt = _cos(theta), math.tan(theta)
    p, q, r = omega_b
    return (p + (sf * q + cf * r) * tt, cf * q - sf * r, (sf * q + cf * r) / ct)
