"""A Kalman filter on position/velocity per axis, in plain floats (the 500 Hz hot path).

States of each axis: p (m), v (m/s), b (accelerometer bias along the axis, m/s^2), c (a
measurement offset, e.g. the barometer's, m). Dynamics with the world-frame acceleration
a = R f + g as the input (an INS):  p' = v,  v' = a - b,  b' = w_b,  c' = w_c.

The axes are decoupled (the bias is estimated in the world frame), and axes that see the same
noise and the same measurements at the same times share one covariance exactly: the estimator
runs one filter for north+east and one for down, so a horizontal step costs one covariance
update, not two. Covariance: 10 named scalars of the symmetric 4x4 matrix.
"""

from __future__ import annotations

import math


class AxisKF:
    __slots__ = (
        "b",
        "c",
        "n",
        "p",
        "p00",
        "p01",
        "p02",
        "p03",
        "p11",
        "p12",
        "p13",
        "p22",
        "p23",
        "p33",
        "q_b",
        "q_c",
        "q_v",
        "v",
    )

    def __init__(self, n_axes: int, accel_noise: float, bias_noise: float, offset_noise: float):
        """Noise densities: accel (m/s^2/rtHz), bias random walk (m/s^3/rtHz), offset (m/rts)."""
        self.n = n_axes
        self.q_v = accel_noise * accel_noise
        self.q_b = bias_noise * bias_noise
        self.q_c = offset_noise * offset_noise
        self.init([0.0] * n_axes, [0.0] * n_axes, 1.0, 1.0, 0.0, 0.0)

    def init(
        self,
        p: list[float],
        v: list[float],
        p_var: float,
        v_var: float,
        b_var: float,
        c_var: float,
        c: list[float] | None = None,
    ) -> None:
        self.p, self.v = list(p), list(v)
        self.b = [0.0] * self.n
        self.c = list(c) if c is not None else [0.0] * self.n
        self.p00, self.p11, self.p22, self.p33 = p_var, v_var, b_var, c_var
        self.p01 = self.p02 = self.p03 = self.p12 = self.p13 = self.p23 = 0.0

    def predict(self, accel: tuple[float, ...], dt: float) -> None:
        """Propagate by dt with the measured world acceleration per axis (m/s^2)."""
        h = 0.5 * dt * dt
        p, v, b = self.p, self.v, self.b
        for i in range(self.n):
            a = accel[i] - b[i]
            p[i] += v[i] * dt + a * h
            v[i] += a * dt
        # P <- F P F^T + Q, F = [[1, dt, -h, 0], [0, 1, -dt, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
        p00, p01, p02, p03 = self.p00, self.p01, self.p02, self.p03
        p11, p12, p13, p22, p23 = self.p11, self.p12, self.p13, self.p22, self.p23
        m00 = p00 + dt * p01 - h * p02
        m01 = p01 + dt * p11 - h * p12
        m02 = p02 + dt * p12 - h * p22
        m11 = p11 - dt * p12
        m12 = p12 - dt * p22
        self.p00 = m00 + dt * m01 - h * m02
        self.p01 = m01 - dt * m02
        self.p02 = m02
        self.p03 = p03 + dt * p13 - h * p23
        self.p11 = m11 - dt * m12 + self.q_v * dt
        self.p12 = m12
        self.p13 = p13 - dt * p23
        self.p22 = p22 + self.q_b * dt
        self.p33 += self.q_c * dt

    def _matrix(self) -> list[list[float]]:
        return [
            [self.p00, self.p01, self.p02, self.p03],
            [self.p01, self.p11, self.p12, self.p13],
            [self.p02, self.p12, self.p22, self.p23],
            [self.p03, self.p13, self.p23, self.p33],
        ]

    def innovation_variance(self, h: tuple[float, float, float, float], r_var: float) -> float:
        m = self._matrix()
        return sum(h[i] * h[j] * m[i][j] for i in range(4) for j in range(4)) + r_var

    def predicted(self, h: tuple[float, float, float, float], axis: int) -> float:
        return h[0] * self.p[axis] + h[1] * self.v[axis] + h[2] * self.b[axis] + h[3] * self.c[axis]

    def update(
        self, h: tuple[float, float, float, float], innovations: list[float], r_var: float
    ) -> None:
        """Scalar-per-axis update z = H x + noise(r_var), same H and R on every axis."""
        m = self._matrix()
        ph = [sum(m[i][j] * h[j] for j in range(4)) for i in range(4)]
        s = sum(h[i] * ph[i] for i in range(4)) + r_var
        k = [x / s for x in ph]
        for axis, y in enumerate(innovations):
            self.p[axis] += k[0] * y
            self.v[axis] += k[1] * y
            self.b[axis] += k[2] * y
            self.c[axis] += k[3] * y
        # Joseph-free form is fine: P - K (P H)^T stays symmetric by construction here
        self.p00 -= k[0] * ph[0]
        self.p01 -= k[0] * ph[1]
        self.p02 -= k[0] * ph[2]
        self.p03 -= k[0] * ph[3]
        self.p11 -= k[1] * ph[1]
        self.p12 -= k[1] * ph[2]
        self.p13 -= k[1] * ph[3]
        self.p22 -= k[2] * ph[2]
        self.p23 -= k[2] * ph[3]
        self.p33 -= k[3] * ph[3]

    def clamp_bias(self, limit: float) -> None:
        self.b = [max(-limit, min(limit, x)) for x in self.b]

    def healthy(self) -> bool:
        """Finite states, non-negative variances."""
        vals = (*self.p, *self.v, *self.b, *self.c, self.p00, self.p11, self.p22, self.p33)
        return math.isfinite(math.fsum(vals)) and min(self.p00, self.p11, self.p22) >= 0.0
