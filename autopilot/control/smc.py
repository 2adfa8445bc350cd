"""Sliding-mode baseline with a boundary layer, position and attitude loops.

Per axis, with e = actual - desired: s = e_dot + lam e and
    accel = ref_ddot - lam e_dot - k_lin s - k_sw sat(s / phi)
(sat(.) = clamp to [-1, 1]: the boundary layer of width phi replaces sign(s) and removes the
chattering a 1 kHz discrete loop would otherwise show). The position accel plus g e3 is the
specific thrust vector, turned into (u1, phi_d, theta_d) exactly as for the other
controllers; the attitude accel becomes moments through the nominal model.
"""

from __future__ import annotations

import math

from autopilot.control.common import (
    AttitudeReference,
    clamp,
    moments_from_angular_accel,
    saturate_inputs,
    thrust_attitude_from_accel,
)
from autopilot.control.params import ControlParams, SMCAxes
from autopilot.types import ControlOutput, Reference, VehicleState
from quadsil.frames import wrap_pi


def smc_accel(e: float, e_dot: float, ref_ddot: float, ax: SMCAxes, i: int) -> tuple[float, float]:
    """(commanded acceleration, s) for one axis."""
    s = e_dot + ax.lam[i] * e
    acc = (
        ref_ddot
        - ax.lam[i] * e_dot
        - ax.k_lin[i] * s
        - ax.k_sw[i] * clamp(s / ax.phi[i], -1.0, 1.0)
    )
    return acc, s


class SMCController:
    name = "smc"

    def __init__(self, params: ControlParams | None = None) -> None:
        self.params = params or ControlParams()
        cf = self.params.smc.command_filter
        self.att_ref = AttitudeReference(cf.omega_n_radps, cf.zeta)
        self._tilt = math.radians(self.params.limits.tilt_max_deg)

    @property
    def hover_thrust_n(self) -> float:
        """m g of the nominal vehicle (N)."""
        return self.params.vehicle.mass_kg * self.params.vehicle.g_mps2

    def reset(self) -> None:
        self.att_ref.reset()

    def finish(self) -> None:
        """Nothing deferred (autopilot.control.base.Controller.finish)."""

    def update(self, t_s: float, state: VehicleState, ref: Reference, dt_s: float) -> ControlOutput:
        p = self.params
        g, lim, veh = p.smc, p.limits, p.vehicle
        xi, v = state.position_m, state.velocity_mps
        eta, om = state.euler_rad, state.euler_rate_radps
        acc = [0.0, 0.0, 0.0]
        s_pos = [0.0, 0.0, 0.0]
        for i in range(3):
            e = xi[i] - ref.position_m[i]
            e_dot = v[i] - ref.velocity_mps[i]
            acc[i], s_pos[i] = smc_accel(e, e_dot, ref.accel_mps2[i], g.position, i)
        u1, phi_raw, theta_raw, *_ = thrust_attitude_from_accel(
            acc[0],
            acc[1],
            acc[2] + veh.g_mps2,
            ref.yaw_rad,
            veh.mass_kg,
            lim.ua_z_min_mps2,
            self._tilt,
        )
        etad, etad_dot, etad_ddot = self.att_ref.sample(
            phi_raw, theta_raw, ref.yaw_rad, ref.yaw_rate_radps, ref.yaw_accel_radps2
        )
        alpha = [0.0, 0.0, 0.0]
        s_att = [0.0, 0.0, 0.0]
        for i in range(3):
            e = eta[i] - etad[i]
            if i == 2:
                e = wrap_pi(e)
            alpha[i], s_att[i] = smc_accel(e, om[i] - etad_dot[i], etad_ddot[i], g.attitude, i)
        m2, m3, m4 = moments_from_angular_accel(
            (alpha[0], alpha[1], alpha[2]), om, veh.inertia_kgm2, veh.arm_m
        )
        u_cmd = (u1, m2, m3, m4)
        u_app = saturate_inputs(u_cmd, lim.thrust_min_n, lim.thrust_max_n, lim.moment_max)
        self.att_ref.advance(phi_raw, theta_raw, dt_s)
        internals = {
            "s_pos": tuple(s_pos),
            "s_att": tuple(s_att),
            "phi_d": etad[0],
            "theta_d": etad[1],
            "psi_d": etad[2],
            "phi_d_raw": phi_raw,
            "theta_d_raw": theta_raw,
        }
        return ControlOutput(u_cmd, u_app, internals)
