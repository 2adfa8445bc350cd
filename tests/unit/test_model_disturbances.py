"""Disturbance models: paper sinusoids, constant, off, seeded gusts (RMS, band, seed)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from simplant.config import DisturbanceParams
from simplant.disturbances import GustDisturbance, make_disturbance


def rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


def test_paper_constant_off():
    d = make_disturbance(DisturbanceParams(), rng())
    t = 1.3
    assert sum(d(t), ()) == pytest.approx((math.sin(t),) * 3 + (4 * math.sin(t),) * 3)
    c = DisturbanceParams(
        model="constant", force_constant_mps2=(0.1, -0.2, 0.3), torque_constant_radps2=(1, 2, 3)
    )
    assert make_disturbance(c, rng())(7.0) == ((0.1, -0.2, 0.3), (1.0, 2.0, 3.0))
    assert make_disturbance(DisturbanceParams(model="off"), rng()) is None


def test_gust_rms_band_mean_and_seed():
    p = DisturbanceParams(
        model="gust",
        force_constant_mps2=(0.3, 0.0, -0.1),
        gust_force_rms_mps2=(0.5, 0.2, 0.1),
        gust_torque_rms_radps2=(0.4, 0.3, 0.0),
        gust_band_hz=(0.1, 2.0),
        gust_components=8,
    )
    g = GustDisturbance(p, rng(3))
    amp, omega, _ = g.components()
    f_hz = omega / (2 * math.pi)
    assert f_hz.min() >= 0.1 - 1e-12 and f_hz.max() <= 2.0 + 1e-12
    # RMS of a sum of sinusoids with distinct frequencies: sqrt(sum a^2 / 2)
    rms = np.sqrt((amp**2).sum(axis=1) / 2)
    assert rms == pytest.approx([0.5, 0.2, 0.1, 0.4, 0.3, 0.0])
    # and sampled over a long window the signal shows that RMS about its mean
    ts = np.linspace(0.0, 2000.0, 40001)
    vals = np.array([sum(g(t), ()) for t in ts])
    assert vals.mean(axis=0) == pytest.approx([0.3, 0.0, -0.1, 0, 0, 0], abs=0.02)
    assert vals.std(axis=0) == pytest.approx([0.5, 0.2, 0.1, 0.4, 0.3, 0.0], rel=0.05, abs=1e-9)
    # smooth: the largest step between 1 ms samples is bounded by sum(a w) h
    h = 1e-3
    a, b = np.array(sum(g(10.0), ())), np.array(sum(g(10.0 + h), ()))
    assert np.all(np.abs(a - b) <= (amp * omega).sum(axis=1) * h + 1e-12)
    # seeded: same seed same gusts, another seed others
    assert GustDisturbance(p, rng(3))(5.0) == g(5.0)
    assert GustDisturbance(p, rng(4))(5.0) != g(5.0)
