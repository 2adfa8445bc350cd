"""The full rigid-body option, behind the same interface as `simplant.model.derivative_paper`.

Here Omega = (p, q, r) is the body FLU angular velocity and the attitude follows the ZYX Euler
kinematics eta_dot = W(eta) Omega. Forces, moments, uncertainty and disturbance terms are the
paper's, unchanged, so the two options differ only in the attitude kinematics (they agree to
first order at small angles; tests show where they part).
"""

from __future__ import annotations

import math

from simplant.model_params import Inputs, ModelParams, State, Vec3

_sin, _cos = math.sin, math.cos


def derivative_rigid_body(s: State, u: Inputs, p: ModelParams, d_t: Vec3, d_tau: Vec3) -> State:
    """s_dot with body rates: eta_dot = W(eta) Omega, Omega_dot = J^-1 (L Sigma - Omega x J
    Omega) + Delta(eta) + D_tau. Singular at theta = +-90 deg (the paper's Assumption 4)."""
    x, y, z, vx, vy, vz, phi, th, psi, w1, w2, w3 = s
    cf, sf = _cos(phi), _sin(phi)
    ct, st = _cos(th), _sin(th)
    cp, sp = _cos(psi), _sin(psi)
    a = u[0] / p.mass_kg
    ax = a * (cp * st * cf + sp * sf) + p.kd_x * x + d_t[0]
    ay = a * (sp * st * cf - cp * sf) + p.kd_y * y + d_t[1]
    az = a * ct * cf - p.gravity_mps2 + p.kd_z * z + d_t[2]
    # W(eta) Omega
    qr = sf * w2 + cf * w3
    dphi = w1 + qr * st / ct
    dth = cf * w2 - sf * w3
    dpsi = qr / ct
    jx, jy, jz = p.jx, p.jy, p.jz
    l = p.arm_length_m
    cx = (jz - jy) * w2 * w3
    cy = (jx - jz) * w3 * w1
    cz = (jy - jx) * w1 * w2
    dw1 = (l * u[1] - cx) / jx + p.keta_x * phi + d_tau[0]
    dw2 = (l * u[2] - cy) / jy + p.keta_y * th + d_tau[1]
    dw3 = (u[3] - cz) / jz + p.keta_z * psi + d_tau[2]
    return (vx, vy, vz, ax, ay, az, dphi, dth, dpsi, dw1, dw2, dw3)
