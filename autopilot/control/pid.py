"""Cascaded PID baseline (the laws only; the cascade is autopilot.control.cascade).

Position: per axis, PID on e = desired - actual plus the reference acceleration (feedforward,
as the paper's alpha1_dot contains it) -> m/s^2. Attitude: PID on the Euler-angle error plus
eta_d_ddot -> rad/s^2. Anti-windup: conditional integration (an axis' integrator holds while
the actuator it feeds was saturated at the previous period) and a clamp |I| <= i_max.
"""

from __future__ import annotations

from autopilot.control.cascade import (
    CascadeController,
    Internals,
    attitude_errors,
    position_errors,
)
from autopilot.control.common import clamp
from autopilot.control.params import ControlParams, PIDAxes
from autopilot.types import Inputs, Reference, Vec3, VehicleState


def pid_term(e: float, e_dot: float, integ: float, ff: float, ax: PIDAxes, i: int) -> float:
    """kp e + kd e_dot + I + feedforward for one axis (e = desired - actual)."""
    return ax.kp[i] * e + ax.kd[i] * e_dot + integ + ff


class PIDController(CascadeController):
    name = "pid"

    def __init__(self, params: ControlParams | None = None) -> None:
        p = params or ControlParams()
        super().__init__(p, p.pid.command_filter)
        self.reset()

    def reset(self) -> None:
        super().reset()
        self.i_pos = [0.0, 0.0, 0.0]
        self.i_att = [0.0, 0.0, 0.0]
        self._thrust_sat = False
        self._moment_sat = [False, False, False]

    def position_law(
        self, state: VehicleState, ref: Reference, dt_s: float
    ) -> tuple[Vec3, Internals]:
        g = self.params.pid
        pp, ff = g.position, (1.0 if g.accel_feedforward else 0.0)
        acc, e_pos = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        for i in range(3):
            e_act, e_dot_act = position_errors(state, ref, i)
            e, e_dot = -e_act, -e_dot_act
            if not self._thrust_sat:
                self.i_pos[i] = clamp(
                    self.i_pos[i] + pp.ki[i] * e * dt_s, -pp.i_max[i], pp.i_max[i]
                )
            acc[i] = pid_term(e, e_dot, self.i_pos[i], ff * ref.accel_mps2[i], pp, i)
            e_pos[i] = e
        return (acc[0], acc[1], acc[2]), {"e_pos": tuple(e_pos), "i_pos": tuple(self.i_pos)}

    def attitude_law(
        self, eta: Vec3, om: Vec3, etad: Vec3, etad_dot: Vec3, etad_ddot: Vec3, dt_s: float
    ) -> tuple[Vec3, Internals]:
        g = self.params.pid
        pa, ff = g.attitude, (1.0 if g.accel_feedforward else 0.0)
        alpha, e_att = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        for i in range(3):
            e_act, e_dot_act = attitude_errors(eta, om, etad, etad_dot, i)
            e, e_dot = -e_act, -e_dot_act
            if not self._moment_sat[i]:
                self.i_att[i] = clamp(
                    self.i_att[i] + pa.ki[i] * e * dt_s, -pa.i_max[i], pa.i_max[i]
                )
            alpha[i] = pid_term(e, e_dot, self.i_att[i], ff * etad_ddot[i], pa, i)
            e_att[i] = e
        return (alpha[0], alpha[1], alpha[2]), {"e_att": tuple(e_att), "i_att": tuple(self.i_att)}

    def saturated(self, u_cmd: Inputs, u_app: Inputs) -> None:
        self._thrust_sat = u_app[0] != u_cmd[0]
        self._moment_sat = [u_app[k] != u_cmd[k] for k in (1, 2, 3)]
