"""Sliding-mode baseline with a boundary layer (the laws only; the cascade is
autopilot.control.cascade).

Per axis, with e = actual - desired: s = e_dot + lam e and
    accel = ref_ddot - lam e_dot - k_lin s - k_sw sat(s / phi)
(sat(.) = clamp to [-1, 1]: the boundary layer of width phi replaces sign(s) and removes the
chattering a 1 kHz discrete loop would otherwise show). Stateless.
"""

from __future__ import annotations

from autopilot.control.cascade import (
    CascadeController,
    Internals,
    attitude_errors,
    position_errors,
)
from autopilot.control.common import clamp
from autopilot.control.params import ControlParams, SMCAxes
from autopilot.types import Reference, Vec3, VehicleState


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


class SMCController(CascadeController):
    name = "smc"

    def __init__(self, params: ControlParams | None = None) -> None:
        p = params or ControlParams()
        super().__init__(p, p.smc.command_filter)

    def position_law(
        self, state: VehicleState, ref: Reference, dt_s: float
    ) -> tuple[Vec3, Internals]:
        acc, s = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        for i in range(3):
            e, e_dot = position_errors(state, ref, i)
            acc[i], s[i] = smc_accel(e, e_dot, ref.accel_mps2[i], self.params.smc.position, i)
        return (acc[0], acc[1], acc[2]), {"s_pos": tuple(s)}

    def attitude_law(
        self, eta: Vec3, om: Vec3, etad: Vec3, etad_dot: Vec3, etad_ddot: Vec3, dt_s: float
    ) -> tuple[Vec3, Internals]:
        alpha, s = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        for i in range(3):
            e, e_dot = attitude_errors(eta, om, etad, etad_dot, i)
            alpha[i], s[i] = smc_accel(e, e_dot, etad_ddot[i], self.params.smc.attitude, i)
        return (alpha[0], alpha[1], alpha[2]), {"s_att": tuple(s)}
