"""The onboard reference library: smooth trajectories with analytic derivatives.

    traj = make_trajectory("circle", radius_m=1.5, omega_radps=0.4)
    ref = traj.sample(t_s)          # autopilot.types.Reference
    traj.duration_s

Names: paper, hover, step, line, circle, helix, figure8, waypoints. `start=` (a Reference or a
VehicleState) blends from that state into the trajectory over `blend_s` seconds without a
jump in position, velocity or acceleration (see `blend.BlendedStart`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from autopilot.trajectory.blend import BlendedStart
from autopilot.trajectory.shapes import Circle, Figure8, Helix, Hover, Line, PaperTrajectory, Step
from autopilot.trajectory.waypoints import Waypoints
from autopilot.types import Reference, VehicleState

_FACTORIES: dict[str, Callable[..., Any]] = {
    "paper": PaperTrajectory,
    "hover": Hover,
    "step": Step,
    "line": Line,
    "circle": Circle,
    "helix": Helix,
    "figure8": Figure8,
    "waypoints": Waypoints,
}
TRAJECTORY_NAMES = tuple(_FACTORIES)


def _tuples(v: Any) -> Any:
    if isinstance(v, list | tuple):
        return tuple(_tuples(x) for x in v)
    return v


def as_reference(start: Reference | VehicleState) -> Reference:
    """A start state as a Reference (a VehicleState starts with zero acceleration)."""
    if isinstance(start, Reference):
        return start
    return Reference(
        position_m=start.position_m,
        velocity_mps=start.velocity_mps,
        yaw_rad=start.euler_rad[2],
        yaw_rate_radps=start.euler_rate_radps[2],
    )


def make_trajectory(
    name: str,
    start: Reference | VehicleState | None = None,
    blend_s: float = 2.0,
    **params: Any,
):
    """Build a library trajectory by name; unknown names or parameters raise ValueError /
    TypeError. With `start`, the result begins at that state and blends into the trajectory."""
    if name not in _FACTORIES:
        raise ValueError(f"unknown trajectory {name!r} (known: {', '.join(TRAJECTORY_NAMES)})")
    if "yaw_deg" in params:
        params["yaw_rad"] = math.radians(float(params.pop("yaw_deg")))
    traj = _FACTORIES[name](**{k: _tuples(v) for k, v in params.items()})
    if start is None:
        return traj
    return BlendedStart(traj, as_reference(start), float(blend_s))


__all__ = [
    "TRAJECTORY_NAMES",
    "BlendedStart",
    "Circle",
    "Figure8",
    "Helix",
    "Hover",
    "Line",
    "PaperTrajectory",
    "Step",
    "Waypoints",
    "as_reference",
    "make_trajectory",
]
