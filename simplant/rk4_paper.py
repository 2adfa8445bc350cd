"""RK4 of the paper's model ("paper" kinematics) with the derivative written out in each stage.

The same arithmetic as `simplant.model.rk4_step(derivative_paper, ...)`, operation for
operation, so the results are bit-identical (tests/unit/test_model.py checks it on random
states); only the Python around it is gone: no call, tuple and parameter look-up per stage
(8 derivative evaluations per 500 Hz step at 1 kHz physics). Constants that do not change
within a step (u1 / m, l u2, l u3, the inertia differences) are computed once per step, as
the same expressions the derivative evaluates. Generated once from the derivative's text;
edit `derivative_paper` and this together.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from simplant.model_params import DisturbanceFn, Inputs, ModelParams, State, disturbance_samples

_sin, _cos = math.sin, math.cos

Rk4Fn = Callable[[State, Inputs, float, float, "DisturbanceFn | None"], State]


def make_rk4_paper(p: ModelParams) -> Rk4Fn:
    """`rk4(s, u, t_s, h_s, dist)` for the paper's kinematics with p's constants bound."""
    mass, grav = p.mass_kg, p.gravity_mps2
    kd_x, kd_y, kd_z = p.kd_x, p.kd_y, p.kd_z
    keta_x, keta_y, keta_z = p.keta_x, p.keta_y, p.keta_z
    jx, jy, jz = p.jx, p.jy, p.jz
    arm = p.arm_length_m
    jzy, jxz, jyx = jz - jy, jx - jz, jy - jx

    def rk4(s: State, u: Inputs, t_s: float, h_s: float, dist: DisturbanceFn | None) -> State:
        d0t, d0r, dmt, dmr, d1t, d1r = disturbance_samples(dist, t_s, h_s)
        hh = 0.5 * h_s
        acc = u[0] / mass
        lu1 = arm * u[1]
        lu2 = arm * u[2]
        u3 = u[3]
        s0, s1, s2, s3, s4, s5, s6, s7, s8, s9, s10, s11 = s
        cf, sf = _cos(s6), _sin(s6)
        ct, st = _cos(s7), _sin(s7)
        cp, sp = _cos(s8), _sin(s8)
        a3 = acc * (cp * st * cf + sp * sf) + kd_x * s0 + d0t[0]
        a4 = acc * (sp * st * cf - cp * sf) + kd_y * s1 + d0t[1]
        a5 = acc * ct * cf - grav + kd_z * s2 + d0t[2]
        a9 = (lu1 - jzy * s10 * s11) / jx + keta_x * s6 + d0r[0]
        a10 = (lu2 - jxz * s11 * s9) / jy + keta_y * s7 + d0r[1]
        a11 = (u3 - jyx * s9 * s10) / jz + keta_z * s8 + d0r[2]
        b_x = s0 + hh * s3
        b_y = s1 + hh * s4
        b_z = s2 + hh * s5
        b_vx = s3 + hh * a3
        b_vy = s4 + hh * a4
        b_vz = s5 + hh * a5
        b_phi = s6 + hh * s9
        b_th = s7 + hh * s10
        b_psi = s8 + hh * s11
        b_w1 = s9 + hh * a9
        b_w2 = s10 + hh * a10
        b_w3 = s11 + hh * a11
        cf, sf = _cos(b_phi), _sin(b_phi)
        ct, st = _cos(b_th), _sin(b_th)
        cp, sp = _cos(b_psi), _sin(b_psi)
        b3 = acc * (cp * st * cf + sp * sf) + kd_x * b_x + dmt[0]
        b4 = acc * (sp * st * cf - cp * sf) + kd_y * b_y + dmt[1]
        b5 = acc * ct * cf - grav + kd_z * b_z + dmt[2]
        b9 = (lu1 - jzy * b_w2 * b_w3) / jx + keta_x * b_phi + dmr[0]
        b10 = (lu2 - jxz * b_w3 * b_w1) / jy + keta_y * b_th + dmr[1]
        b11 = (u3 - jyx * b_w1 * b_w2) / jz + keta_z * b_psi + dmr[2]
        c_x = s0 + hh * b_vx
        c_y = s1 + hh * b_vy
        c_z = s2 + hh * b_vz
        c_vx = s3 + hh * b3
        c_vy = s4 + hh * b4
        c_vz = s5 + hh * b5
        c_phi = s6 + hh * b_w1
        c_th = s7 + hh * b_w2
        c_psi = s8 + hh * b_w3
        c_w1 = s9 + hh * b9
        c_w2 = s10 + hh * b10
        c_w3 = s11 + hh * b11
        cf, sf = _cos(c_phi), _sin(c_phi)
        ct, st = _cos(c_th), _sin(c_th)
        cp, sp = _cos(c_psi), _sin(c_psi)
        c3 = acc * (cp * st * cf + sp * sf) + kd_x * c_x + dmt[0]
        c4 = acc * (sp * st * cf - cp * sf) + kd_y * c_y + dmt[1]
        c5 = acc * ct * cf - grav + kd_z * c_z + dmt[2]
        c9 = (lu1 - jzy * c_w2 * c_w3) / jx + keta_x * c_phi + dmr[0]
        c10 = (lu2 - jxz * c_w3 * c_w1) / jy + keta_y * c_th + dmr[1]
        c11 = (u3 - jyx * c_w1 * c_w2) / jz + keta_z * c_psi + dmr[2]
        e_x = s0 + h_s * c_vx
        e_y = s1 + h_s * c_vy
        e_z = s2 + h_s * c_vz
        e_vx = s3 + h_s * c3
        e_vy = s4 + h_s * c4
        e_vz = s5 + h_s * c5
        e_phi = s6 + h_s * c_w1
        e_th = s7 + h_s * c_w2
        e_psi = s8 + h_s * c_w3
        e_w1 = s9 + h_s * c9
        e_w2 = s10 + h_s * c10
        e_w3 = s11 + h_s * c11
        cf, sf = _cos(e_phi), _sin(e_phi)
        ct, st = _cos(e_th), _sin(e_th)
        cp, sp = _cos(e_psi), _sin(e_psi)
        e3 = acc * (cp * st * cf + sp * sf) + kd_x * e_x + d1t[0]
        e4 = acc * (sp * st * cf - cp * sf) + kd_y * e_y + d1t[1]
        e5 = acc * ct * cf - grav + kd_z * e_z + d1t[2]
        e9 = (lu1 - jzy * e_w2 * e_w3) / jx + keta_x * e_phi + d1r[0]
        e10 = (lu2 - jxz * e_w3 * e_w1) / jy + keta_y * e_th + d1r[1]
        e11 = (u3 - jyx * e_w1 * e_w2) / jz + keta_z * e_psi + d1r[2]
        h6 = h_s / 6.0
        return (
            s0 + h6 * (s3 + 2.0 * (b_vx + c_vx) + e_vx),
            s1 + h6 * (s4 + 2.0 * (b_vy + c_vy) + e_vy),
            s2 + h6 * (s5 + 2.0 * (b_vz + c_vz) + e_vz),
            s3 + h6 * (a3 + 2.0 * (b3 + c3) + e3),
            s4 + h6 * (a4 + 2.0 * (b4 + c4) + e4),
            s5 + h6 * (a5 + 2.0 * (b5 + c5) + e5),
            s6 + h6 * (s9 + 2.0 * (b_w1 + c_w1) + e_w1),
            s7 + h6 * (s10 + 2.0 * (b_w2 + c_w2) + e_w2),
            s8 + h6 * (s11 + 2.0 * (b_w3 + c_w3) + e_w3),
            s9 + h6 * (a9 + 2.0 * (b9 + c9) + e9),
            s10 + h6 * (a10 + 2.0 * (b10 + c10) + e10),
            s11 + h6 * (a11 + 2.0 * (b11 + c11) + e11),
        )

    return rk4
