"""Disturbance observer rate, auxiliary system, RBF update law: each in isolation."""

from __future__ import annotations

import math

import pytest

from autopilot.control.observer import AuxiliarySystem, DisturbanceObserver
from autopilot.control.rbf import RBFNet


@pytest.mark.parametrize("gain", [5.0, 30.0])
def test_observer_converges_on_constant_disturbance_at_its_gain(gain):
    """x_dot = f + D with D constant: D_hat(t) = D (1 - exp(-L t)) (first order, rate L)."""
    dt = 1e-4
    d = (0.7, -1.2, 2.0)
    obs = DisturbanceObserver((gain, gain, gain))
    x = [0.0, 0.0, 0.0]
    f = (0.3, 0.0, -9.81)  # known model acceleration
    t = 0.0
    checks = {round(1.0 / gain / dt): 1.0 / gain, round(3.0 / gain / dt): 3.0 / gain}
    for k in range(round(3.0 / gain / dt) + 1):
        dh = obs.estimate(x)
        if k in checks:
            frac = 1.0 - math.exp(-gain * checks[k])
            for i in range(3):
                # explicit Euler at L dt <= 0.003 is within 0.5 % of the continuous rate
                assert dh[i] == pytest.approx(d[i] * frac, rel=5e-3)
        obs.advance(f, (0.0, 0.0, 0.0), dh, dt)
        for i in range(3):
            x[i] += dt * (f[i] + d[i])
        t += dt


def test_observer_first_estimate_is_zero():
    obs = DisturbanceObserver((5.0, 5.0, 5.0))
    assert obs.estimate((3.0, -1.0, 2.0)) == (0.0, 0.0, 0.0)


def test_auxiliary_states_stay_exactly_zero_without_shortfall():
    aux = AuxiliarySystem((5.0, 5.0, 5.0), (5.0, 5.0, 5.0))
    for _ in range(1000):
        aux.advance((0.0, 0.0, 0.0), 0.001)
    assert aux.a == [0.0, 0.0, 0.0] and aux.b == [0.0, 0.0, 0.0]


def test_auxiliary_steady_state_under_constant_shortfall():
    ka, kb, s = 5.0, 4.0, -2.0
    aux = AuxiliarySystem((ka,) * 3, (kb,) * 3)
    for _ in range(20000):
        aux.advance((s, s, s), 0.001)
    assert aux.b[0] == pytest.approx(s / kb, rel=1e-6)
    assert aux.a[0] == pytest.approx(s / kb / ka, rel=1e-6)


def test_rbf_basis_is_the_gaussian_of_the_distance_to_each_centre():
    net = RBFNet(n_inputs=6, n_nodes=5, spread=1.0, width=1.5)
    z = (0.3, -0.2, 0.5, 1.0, -0.7, 0.1)
    h = net.basis(z)
    for c, hj in zip(net.centres, h, strict=True):
        d2 = sum((zi - c) ** 2 for zi in z)
        assert hj == pytest.approx(math.exp(-d2 / (2 * 1.5**2)), rel=1e-12)


def test_rbf_update_follows_the_leakage_law():
    """W_dot = gamma (h e^T L^-1 - rho W): with h, e fixed, W -> h e^T L^-1 / rho."""
    net = RBFNet(n_inputs=6, n_nodes=3, gamma=2.0, rho=0.5)
    h = net.basis((0.1,) * 6)
    e, linv = (1.0, -2.0, 0.5), (0.2, 0.2, 0.2)
    for _ in range(20000):
        net.update(h, e, linv, 0.001)
    for j in range(3):
        for i in range(3):
            assert net.w[j][i] == pytest.approx(h[j] * e[i] * linv[i] / 0.5, rel=1e-6)
