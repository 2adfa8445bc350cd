"""Cascaded PID baseline: position PID -> specific thrust vector -> (u1, phi_d, theta_d);
Euler-angle PID -> angular acceleration -> moments through the nominal model.

Anti-windup: conditional integration (an axis' integrator holds while the actuator it feeds
was saturated at the previous step) and a clamp |I| <= i_max on the integral term.
The same thrust/attitude extraction and command filter as the finite-time controller, so
the comparison differs only in the control laws.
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
from autopilot.control.params import ControlParams
from autopilot.types import ControlOutput, Reference, VehicleState
from quadsil.frames import wrap_pi


class PIDController:
    name = "pid"

    def __init__(self, params: ControlParams | None = None) -> None:
        self.params = params or ControlParams()
        cf = self.params.pid.command_filter
        self.att_ref = AttitudeReference(cf.omega_n_radps, cf.zeta)
        self._tilt = math.radians(self.params.limits.tilt_max_deg)
        self.reset()

    @property
    def hover_thrust_n(self) -> float:
        """m g of the nominal vehicle (N)."""
        return self.params.vehicle.mass_kg * self.params.vehicle.g_mps2

    def reset(self) -> None:
        self.i_pos = [0.0, 0.0, 0.0]
        self.i_att = [0.0, 0.0, 0.0]
        self._thrust_sat = False
        self._moment_sat = [False, False, False]
        self.att_ref.reset()

    def finish(self) -> None:
        """Nothing deferred (autopilot.control.base.Controller.finish)."""

    def update(self, t_s: float, state: VehicleState, ref: Reference, dt_s: float) -> ControlOutput:
        p = self.params
        g, lim, veh = p.pid, p.limits, p.vehicle
        xi, v = state.position_m, state.velocity_mps
        eta, om = state.euler_rad, state.euler_rate_radps
        pp = g.position
        ff = 1.0 if g.accel_feedforward else 0.0
        acc = [0.0, 0.0, 0.0]
        e_pos = [0.0, 0.0, 0.0]
        for i in range(3):
            e = ref.position_m[i] - xi[i]
            e_dot = ref.velocity_mps[i] - v[i]
            if not self._thrust_sat:
                self.i_pos[i] = clamp(
                    self.i_pos[i] + pp.ki[i] * e * dt_s, -pp.i_max[i], pp.i_max[i]
                )
            acc[i] = pp.kp[i] * e + pp.kd[i] * e_dot + self.i_pos[i] + ff * ref.accel_mps2[i]
            e_pos[i] = e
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
        pa = g.attitude
        alpha = [0.0, 0.0, 0.0]
        e_att = [0.0, 0.0, 0.0]
        for i in range(3):
            e = etad[i] - eta[i]
            if i == 2:
                e = wrap_pi(e)
            e_dot = etad_dot[i] - om[i]
            if not self._moment_sat[i]:
                self.i_att[i] = clamp(
                    self.i_att[i] + pa.ki[i] * e * dt_s, -pa.i_max[i], pa.i_max[i]
                )
            alpha[i] = pa.kp[i] * e + pa.kd[i] * e_dot + self.i_att[i] + ff * etad_ddot[i]
            e_att[i] = e
        m2, m3, m4 = moments_from_angular_accel(
            (alpha[0], alpha[1], alpha[2]), om, veh.inertia_kgm2, veh.arm_m
        )
        u_cmd = (u1, m2, m3, m4)
        u_app = saturate_inputs(u_cmd, lim.thrust_min_n, lim.thrust_max_n, lim.moment_max)
        self._thrust_sat = u_app[0] != u1
        self._moment_sat = [u_app[k] != u_cmd[k] for k in (1, 2, 3)]
        self.att_ref.advance(phi_raw, theta_raw, dt_s)
        internals = {
            "e_pos": tuple(e_pos),
            "e_att": tuple(e_att),
            "i_pos": tuple(self.i_pos),
            "i_att": tuple(self.i_att),
            "phi_d": etad[0],
            "theta_d": etad[1],
            "psi_d": etad[2],
            "phi_d_raw": phi_raw,
            "theta_d_raw": theta_raw,
        }
        return ControlOutput(u_cmd, u_app, internals)
