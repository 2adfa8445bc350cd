"""Typed hand-offs inside the autopilot: estimator -> flight logic -> controller.

All in the internal frame (world ENU, body FLU, z up; see `quadsil.frames`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

Vec3 = tuple[float, float, float]
Inputs = tuple[float, float, float, float]  # (u1 thrust N, u2, u3, u4 moments as in the paper)

ZERO3: Vec3 = (0.0, 0.0, 0.0)


# Not frozen: built every control step, and a frozen dataclass's __init__ costs a call per
# field (~10x a plain one). Treat it as read-only (dataclasses.replace for a changed copy).
@dataclass(slots=True)
class VehicleState:
    """Estimated (or true) state, internal frame.

    `euler_rate_radps` is eta_dot, which is the paper's Omega (its model sets eta_dot = Omega);
    `body_rate_radps` is the body FLU angular velocity a gyro measures. They agree at small
    angles; the paper's controller uses the former.
    """

    position_m: Vec3 = ZERO3  # world ENU
    velocity_mps: Vec3 = ZERO3  # world ENU
    euler_rad: Vec3 = ZERO3  # (phi, theta, psi), ZYX of R_b^e
    euler_rate_radps: Vec3 = ZERO3  # eta_dot
    body_rate_radps: Vec3 = ZERO3  # body FLU


# Not frozen: built every control step, and a frozen dataclass's __init__ costs a call per
# field (~10x a plain one). Treat it as read-only (dataclasses.replace for a changed copy).
@dataclass(slots=True)
class Reference:
    """Desired trajectory sample, internal frame, with analytic derivatives."""

    position_m: Vec3 = ZERO3
    velocity_mps: Vec3 = ZERO3
    accel_mps2: Vec3 = ZERO3
    jerk_mps3: Vec3 = ZERO3
    yaw_rad: float = 0.0
    yaw_rate_radps: float = 0.0
    yaw_accel_radps2: float = 0.0


@dataclass(slots=True)
class ControlOutput:
    """One controller step. `u_commanded` is what the law asks for, `u_applied` the same
    saturated to the limits (thrust in [0, Tmax], |moments| <= Mmax). `internals` holds
    named signals for telemetry and plots (observer estimates, weight norms, auxiliary
    states, desired roll/pitch...), each a float or a tuple of floats."""

    u_commanded: Inputs
    u_applied: Inputs
    internals: dict[str, Any] = field(default_factory=dict)
