"""The one controller interface every control law implements."""

from __future__ import annotations

from typing import Protocol

from autopilot.control.params import ControlParams
from autopilot.types import ControlOutput, Reference, VehicleState


class Controller(Protocol):
    """State + reference + time in; commanded and saturated inputs plus internals out.

    Deterministic: the same sequence of calls after `reset()` gives the same outputs.
    `dt_s` is the time since the previous call (the controller's fixed period).
    """

    name: str
    params: ControlParams  # the gains it was built with (a PARAM_SET compares against them)

    @property
    def hover_thrust_n(self) -> float:
        """m g of the nominal vehicle (N): the landing detector and the NaN fallback use it."""
        ...

    def reset(self) -> None: ...

    def update(
        self, t_s: float, state: VehicleState, ref: Reference, dt_s: float
    ) -> ControlOutput: ...

    def finish(self) -> None:
        """Called after the inputs of the last `update()` are on the wire: advance internal
        states there, out of the sensor-to-actuator path. A law with nothing to defer does
        nothing."""
        ...
