"""Decoding of the peer's HIL_ACTUATOR_CONTROLS into the plant's inputs (u1..u4).

Two interpretations (the vehicle file's `actuators.mode`, or `simplant --actuators`):
- `decode_actuators` ("wrench", quadsil's own): controls[0..3] = thrust and body-FRD moments
  scaled to the limits (`quadsil.wire`); NaN/inf entries read as 0 and are counted.
- `decode_motor_commands` ("quad_x", PX4's): controls[0..3] = motors 1..4 in [0, 1]; the
  motor model (`simplant.motors`) turns them into inputs when the step is taken. A message
  with a NaN/inf or out-of-range motor command is rejected whole (counted; the plant holds
  the last accepted commands), as an ESC ignores a corrupt frame.
Inputs are zero unless the armed flag is set.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from quadsil import wire
from simplant.motors import MotorParams, Motors, QuadXMotors, valid_command

Inputs = tuple[float, float, float, float]
ZERO_INPUTS: Inputs = (0.0, 0.0, 0.0, 0.0)


# Not frozen: this record is built every step, and a frozen dataclass's __init__ costs a call
# per field (~10x a plain one). Treat it as read-only (dataclasses.replace for a changed copy).
@dataclass(slots=True)
class Actuators:
    """One decoded HIL_ACTUATOR_CONTROLS."""

    time_usec: int
    inputs: Inputs  # (u1 N, u2..u4 body FLU), clamped to the limits; zero unless armed
    armed: bool
    lockstep: bool
    nonfinite: int  # NaN/inf entries among controls[0..3], each read as 0
    motors: Motors | None = None  # quad_x: the accepted motor commands in [0, 1]
    rejected: bool = False  # quad_x: a NaN/inf or out-of-range motor command, not used


def decode_actuators(
    msg: Any, thrust_full_n: float = wire.THRUST_MAX_N, moment_full: float = wire.MOMENT_MAX
) -> Actuators:
    """HIL_ACTUATOR_CONTROLS -> Actuators via `quadsil.wire.inputs_from_controls`, scaled by
    the vehicle's full scale (its thrust_max_n and moment_max)."""
    u, bad = wire.inputs_from_controls(msg.controls, thrust_full_n, moment_full)
    armed = bool(msg.mode & wire.MAV_MODE_FLAG_SAFETY_ARMED)
    return Actuators(
        time_usec=int(msg.time_usec),
        inputs=u if armed else ZERO_INPUTS,
        armed=armed,
        lockstep=bool(msg.flags & wire.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP),
        nonfinite=bad,
    )


def decode_motor_commands(msg: Any) -> Actuators:
    """HIL_ACTUATOR_CONTROLS with per-motor commands (quad_x) -> Actuators (inputs unset:
    the motor model computes them per step). Invalid commands reject the message's motors."""
    raw = [float(v) for v in msg.controls[:4]]
    ok = all(valid_command(v) for v in raw)
    nonfinite = sum(1 for v in raw if not math.isfinite(v))
    return Actuators(
        time_usec=int(msg.time_usec),
        inputs=ZERO_INPUTS,
        armed=bool(msg.mode & wire.MAV_MODE_FLAG_SAFETY_ARMED),
        lockstep=bool(msg.flags & wire.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP),
        nonfinite=nonfinite,
        motors=tuple(min(1.0, max(0.0, v)) for v in raw) if ok else None,  # type: ignore[arg-type]
        rejected=not ok,
    )


def motor_params(vehicle: Any) -> MotorParams:
    """The motor model's parameters from a `VehicleParams` (its [actuators] table)."""
    a = vehicle.actuators
    return MotorParams(
        arm_length_m=vehicle.arm_length_m,
        motor_thrust_max_n=a.motor_thrust_max_n,
        yaw_moment_m=a.yaw_moment_m,
        thrust_curve_factor=a.thrust_curve_factor,
        time_constant_s=a.time_constant_s,
    )


class ActuatorInterpreter:
    """Decodes each HIL_ACTUATOR_CONTROLS and gives the inputs of each step taken.

    mode "wrench": the inputs are the decoded ones. mode "quad_x": the last accepted motor
    commands go through the motor model (its lag advances once per step, armed or not).
    """

    def __init__(self, mode: str = "wrench", vehicle: Any = None) -> None:
        if mode not in ("wrench", "quad_x"):
            raise ValueError(f"actuators: expected wrench or quad_x, got {mode!r}")
        self.mode = mode
        self.motors = QuadXMotors(motor_params(vehicle)) if mode == "quad_x" else None
        # wrench: normalised by the vehicle's limits (the autopilot must use the same)
        self.full_scale = (
            getattr(vehicle, "thrust_max_n", wire.THRUST_MAX_N),
            getattr(vehicle, "moment_max", wire.MOMENT_MAX),
        )
        self.commands: Motors = (0.0, 0.0, 0.0, 0.0)

    def reset(self) -> None:
        self.commands = (0.0, 0.0, 0.0, 0.0)
        if self.motors is not None:
            self.motors.reset()

    def decode(self, msg: Any) -> Actuators:
        if self.motors is None:
            return decode_actuators(msg, *self.full_scale)
        return decode_motor_commands(msg)

    def step_inputs(self, a: Actuators | None, dt_s: float) -> tuple[Inputs, bool]:
        """(inputs to hold over the next dt_s, armed) for the controls `a` (None: none)."""
        armed = a is not None and a.armed
        if self.motors is None:
            return (a.inputs if a is not None else ZERO_INPUTS), armed
        if a is not None and a.motors is not None:
            self.commands = a.motors
        return self.motors.step(self.commands if armed else (0.0, 0.0, 0.0, 0.0), dt_s), armed
