"""The one controller interface every control law implements."""

from __future__ import annotations

from typing import Protocol

from autopilot.types import ControlOutput, Reference, VehicleState


class Controller(Protocol):
    """State + reference + time in; commanded and saturated inputs plus internals out.

    Deterministic: the same sequence of calls after `reset()` gives the same outputs.
    `dt_s` is the time since the previous call (the controller's fixed period).
    """

    name: str

    def reset(self) -> None: ...

    def update(
        self, t_s: float, state: VehicleState, ref: Reference, dt_s: float
    ) -> ControlOutput: ...
