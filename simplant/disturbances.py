"""External disturbances D_t (world ENU, m/s^2) and D_tau (rad/s^2, added to Omega_dot).

Each model is a pure function of time (seeded at construction), so RK4 can sample it at any
substep time and a run is reproducible from its seed. The uncertainty terms Delta(xi),
Delta(eta) depend on the state and live in `simplant.model`.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from simplant.config import DisturbanceParams
from simplant.model import DisturbanceFn, Vec3

ZERO3: Vec3 = (0.0, 0.0, 0.0)


class PaperDisturbance:
    """The paper's D_t = [sin t]*3, D_tau = [4 sin t]*3, generalised per axis: each of the six
    channels has its own amplitude, frequency and phase (DisturbanceParams.sinusoid_axes)."""

    def __init__(self, p: DisturbanceParams) -> None:
        (at, wt, pt), (ar, wr, pr) = p.sinusoid_axes()
        self._a = tuple(at) + tuple(ar)
        self._w = tuple(wt) + tuple(wr)
        self._ph = tuple(pt) + tuple(pr)
        # the paper's own case (one frequency and phase): one sin per call
        self._common = len(set(self._w)) == 1 and len(set(self._ph)) == 1

    def __call__(self, t_s: float) -> tuple[Vec3, Vec3]:
        a = self._a
        if self._common:
            s = math.sin(self._w[0] * t_s + self._ph[0])
            return (a[0] * s, a[1] * s, a[2] * s), (a[3] * s, a[4] * s, a[5] * s)
        w, ph, sin = self._w, self._ph, math.sin
        v = [a[i] * sin(w[i] * t_s + ph[i]) for i in range(6)]
        return (v[0], v[1], v[2]), (v[3], v[4], v[5])


class ConstantDisturbance:
    def __init__(self, p: DisturbanceParams) -> None:
        self._v = (tuple(p.force_constant_mps2), tuple(p.torque_constant_radps2))

    def __call__(self, t_s: float) -> tuple[Vec3, Vec3]:
        return self._v  # type: ignore[return-value]


class GustDisturbance:
    """Constant part + a sum of sinusoids per axis: a cheap, smooth, seeded stand-in for
    turbulence. Per axis, `n` components with frequencies log-spaced over the band (each
    jittered within its slot) and random phases; equal amplitudes A = rms sqrt(2 / n), so the
    long-run RMS of each axis about its mean is the configured one."""

    def __init__(self, p: DisturbanceParams, rng: np.random.Generator) -> None:
        n = p.gust_components
        lo, hi = p.gust_band_hz
        edges = np.geomspace(lo, hi if hi > lo else lo * 1.0000001, n + 1)
        self._mean = np.array(tuple(p.force_constant_mps2) + tuple(p.torque_constant_radps2))
        rms = tuple(p.gust_force_rms_mps2) + tuple(p.gust_torque_rms_radps2)
        # rows: D_t x, y, z, D_tau x, y, z; columns: components (drawn in this order)
        amp, omega, phase = np.zeros((6, n)), np.zeros((6, n)), np.zeros((6, n))
        for axis in range(6):
            f_hz = edges[:-1] * (edges[1:] / edges[:-1]) ** rng.uniform(0.0, 1.0, n)
            omega[axis] = 2.0 * math.pi * f_hz
            phase[axis] = rng.uniform(0.0, 2.0 * math.pi, n)
            amp[axis] = rms[axis] * math.sqrt(2.0 / n)
        self._amp, self._omega, self._phase = amp, omega, phase

    def __call__(self, t_s: float) -> tuple[Vec3, Vec3]:
        # one vectorised evaluation of the 6 n sinusoids (~3.5 us for n = 6)
        v = (
            self._mean + (self._amp * np.sin(self._omega * t_s + self._phase)).sum(axis=1)
        ).tolist()
        return (v[0], v[1], v[2]), (v[3], v[4], v[5])

    def components(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(amplitude, omega rad/s, phase rad), each 6 x n: rows D_t xyz then D_tau xyz."""
        return self._amp.copy(), self._omega.copy(), self._phase.copy()


class DelayedDisturbance:
    """Zero before `start_s` of plant time, then `inner(t - start_s)`: the disturbance of a
    scenario whose vehicle must first take off calm (the paper's, flown by PX4 in `make
    compare`), meeting it in its own phase when the run proper starts."""

    def __init__(self, inner: DisturbanceFn, start_s: float) -> None:
        self._inner, self._start = inner, start_s

    def __call__(self, t_s: float) -> tuple[Vec3, Vec3]:
        if t_s < self._start:
            return ZERO3, ZERO3
        return self._inner(t_s - self._start)


def make_disturbance(p: DisturbanceParams, rng: np.random.Generator) -> DisturbanceFn | None:
    """The disturbance function of a scenario, or None when it is off."""
    if p.model == "off":
        return None
    if p.start_s > 0.0:
        inner = make_disturbance(replace(p, start_s=0.0), rng)
        return None if inner is None else DelayedDisturbance(inner, p.start_s)
    if p.model == "paper":
        return PaperDisturbance(p)
    if p.model == "constant":
        return ConstantDisturbance(p)
    if p.model == "gust":
        return GustDisturbance(p, rng)
    raise ValueError(f"unknown disturbance model {p.model!r}")
