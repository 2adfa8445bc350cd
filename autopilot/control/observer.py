"""The paper's nonlinear disturbance observer and the saturation auxiliary system.

Observer, per loop (x the measured velocity: beta for position, Omega for attitude):
    D_hat = L (x - H),    H_dot = f_known + NN + D_hat
where f_known is the model acceleration with the APPLIED (saturated) inputs. Then
D_hat_dot = L (x_dot - H_dot) = L (D_lumped - D_hat), D_lumped = D + Delta - NN: a first-order
estimate of the lumped disturbance with time constant 1/L (per axis).

Auxiliary system (position: c1, c2; attitude: p1, p2):
    lambda_a_dot = -k_a lambda_a + lambda_b,    lambda_b_dot = -k_b lambda_b + shortfall
with the shortfall the acceleration the saturation took away (zero while nothing saturates,
so the states stay exactly zero from a zero start).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from autopilot.types import Vec3


@dataclass(slots=True)
class DisturbanceObserver:
    """D_hat = L (x - H), H_dot = f_known + nn + D_hat; explicit Euler at the control rate."""

    gain: Vec3 = (5.0, 5.0, 5.0)  # L, 1/s
    h: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    started: bool = False

    def reset(self) -> None:
        self.h = [0.0, 0.0, 0.0]
        self.started = False

    def estimate(self, x: Sequence[float]) -> Vec3:
        """D_hat for the measured velocity x; the first call sets H = x so D_hat starts at 0."""
        h = self.h
        if not self.started:
            h[0], h[1], h[2] = x[0], x[1], x[2]
            self.started = True
        g = self.gain
        return (g[0] * (x[0] - h[0]), g[1] * (x[1] - h[1]), g[2] * (x[2] - h[2]))

    def advance(
        self, f_known: Sequence[float], nn: Sequence[float], d_hat: Sequence[float], dt_s: float
    ) -> None:
        """H += dt (f_known + nn + D_hat), f_known with the applied inputs."""
        h = self.h
        h[0] += dt_s * (f_known[0] + nn[0] + d_hat[0])
        h[1] += dt_s * (f_known[1] + nn[1] + d_hat[1])
        h[2] += dt_s * (f_known[2] + nn[2] + d_hat[2])


@dataclass(slots=True)
class AuxiliarySystem:
    """lambda_a_dot = -ka lambda_a + lambda_b, lambda_b_dot = -kb lambda_b + shortfall."""

    ka: Vec3 = (5.0, 5.0, 5.0)
    kb: Vec3 = (5.0, 5.0, 5.0)
    a: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    b: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])

    def reset(self) -> None:
        self.a = [0.0, 0.0, 0.0]
        self.b = [0.0, 0.0, 0.0]

    def rates(self) -> Vec3:
        """lambda_a_dot (needed by the virtual control's derivative)."""
        a, b, ka = self.a, self.b, self.ka
        return (-ka[0] * a[0] + b[0], -ka[1] * a[1] + b[1], -ka[2] * a[2] + b[2])

    def advance(self, shortfall: Sequence[float], dt_s: float) -> None:
        """One explicit-Euler step; shortfall = acceleration lost to saturation."""
        a, b, ka, kb = self.a, self.b, self.ka, self.kb
        for i in range(3):
            ai, bi = a[i], b[i]
            a[i] = ai + dt_s * (-ka[i] * ai + bi)
            b[i] = bi + dt_s * (-kb[i] * bi + shortfall[i])
