"""The quad-x motor model: four per-motor commands in [0, 1] -> the paper's inputs (u1..u4).

This is how PX4 (and any flight stack with its own mixer) drives simplant: HIL_ACTUATOR_CONTROLS
controls[0..3] are motors 1..4 in PX4's quad-x order (`CA_ROTOR0..3` of airframe 10016, the
iris), not a thrust/moment wrench. All geometry is body FRD, metres, from the centre of mass:

    motor  position (FRD)     spin  yaw moment (FRD z) per N of thrust
      1    (+c, +c) front R   CCW   +k
      2    (-c, -c) rear L    CCW   +k
      3    (+c, -c) front L   CW    -k
      4    (-c, +c) rear R    CW    -k          c = l / sqrt(2), l = arm length

Per motor i: relative thrust r_i = f u_i^2 + (1 - f) u_i (f = `thrust_curve_factor`, PX4's
THR_MDL_FAC; 0 = thrust proportional to the command), thrust T_i = r_i * T_max, optionally
through a first-order lag of time constant tau (`time_constant_s`; 0 = none). Then, with each
rotor's thrust along -z_FRD at (px_i, py_i):

    u1 = sum T_i                       (N)
    tau_FRD = (sum -py_i T_i, sum px_i T_i, sum km_i T_i)   (N m)
    u2 = tau_x / l,  u3 = -tau_y / l,  u4 = -tau_z          (body FLU, as L = diag(l, l, 1))

The plant then saturates (u1 <= 9 N, |u2..u4| <= 8 N m as always); with T_max = 2.25 N the
motors bind first. The geometry and the wrench are quadsil/mixer.py's (shared with the
autopilot's mixer); the lag is here, and `QuadXMotors` only keeps its state.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from quadsil.mixer import (  # the geometry both sides share (the autopilot's --mixer too)
    QUAD_X_LAYOUT,
    Inputs,
    MixerParams,
    Motors,
    Rotor,
    quad_x_rotors,
    relative_thrust,
    wrench_from_thrusts,
)

__all__ = [
    "QUAD_X_LAYOUT",
    "Inputs",
    "MotorParams",
    "Motors",
    "QuadXMotors",
    "Rotor",
    "lag_mean",
    "quad_x_rotors",
    "relative_thrust",
    "valid_command",
    "wrench_from_thrusts",
]

COMMAND_TOLERANCE = 1e-6  # commands within this of [0, 1] are clamped, further out rejected


def valid_command(u: float) -> bool:
    """A motor command simplant accepts: finite and within [0, 1] (tolerance 1e-6)."""
    return math.isfinite(u) and -COMMAND_TOLERANCE <= u <= 1.0 + COMMAND_TOLERANCE


def lag_mean(target: float, start: float, dt_s: float, tau_s: float) -> tuple[float, float]:
    """First-order lag x' = (target - x) / tau over dt from x = start: (mean over the step,
    value at its end). The mean is what a zero-order-hold step should apply (same impulse)."""
    if tau_s <= 0.0:
        return target, target
    a = math.exp(-dt_s / tau_s)
    end = target + (start - target) * a
    mean = target + (start - target) * tau_s / dt_s * (1.0 - a)
    return mean, end


@dataclass(frozen=True, slots=True)
class MotorParams(MixerParams):
    """What `QuadXMotors` needs (the vehicle file's [actuators] table): the mixer's motors
    and their lag."""

    time_constant_s: float = 0.0


class QuadXMotors:
    """Motor commands -> inputs, with the lag's state (one thrust per motor, N)."""

    def __init__(self, p: MotorParams) -> None:
        self.p = p
        self.rotors = quad_x_rotors(p.arm_length_m, p.yaw_moment_m)
        self.thrust_n: list[float] = [0.0] * 4

    def reset(self) -> None:
        self.thrust_n = [0.0] * 4

    def commanded_thrusts(self, commands: Sequence[float]) -> Motors:
        """Valid commands (see `valid_command`) -> steady-state thrust per motor (N)."""
        p = self.p
        return tuple(  # type: ignore[return-value]
            relative_thrust(min(1.0, max(0.0, u)), p.thrust_curve_factor) * p.motor_thrust_max_n
            for u in commands[:4]
        )

    def step(self, commands: Sequence[float], dt_s: float) -> Inputs:
        """The inputs to hold over the next dt_s for these (valid) commands; advances the lag."""
        target = self.commanded_thrusts(commands)
        tau = self.p.time_constant_s
        applied = []
        for i in range(4):
            mean, self.thrust_n[i] = lag_mean(target[i], self.thrust_n[i], dt_s, tau)
            applied.append(mean)
        return wrench_from_thrusts(applied, self.rotors, self.p.arm_length_m)
