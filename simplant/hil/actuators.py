"""Decoding of the peer's HIL_ACTUATOR_CONTROLS into the plant's inputs (u1..u4).

`decode_actuators` reads the wrench convention of `quadsil.wire` (controls[0..3] = thrust and
moments scaled to the limits); inputs are zero unless the armed flag is set.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from quadsil import wire

Inputs = tuple[float, float, float, float]
ZERO_INPUTS: Inputs = (0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class Actuators:
    """One decoded HIL_ACTUATOR_CONTROLS."""

    time_usec: int
    inputs: Inputs  # (u1 N, u2..u4 body FLU), clamped to the limits; zero unless armed
    armed: bool
    lockstep: bool
    nonfinite: int  # NaN/inf entries among controls[0..3], each read as 0


def decode_actuators(msg: Any) -> Actuators:
    """HIL_ACTUATOR_CONTROLS -> Actuators via `quadsil.wire.inputs_from_controls`."""
    u, bad = wire.inputs_from_controls(msg.controls)
    armed = bool(msg.mode & wire.MAV_MODE_FLAG_SAFETY_ARMED)
    return Actuators(
        time_usec=int(msg.time_usec),
        inputs=u if armed else ZERO_INPUTS,
        armed=armed,
        lockstep=bool(msg.flags & wire.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP),
        nonfinite=bad,
    )
