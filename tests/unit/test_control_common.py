"""The shared control math: sig powers, extraction of thrust and attitude, command filter."""

from __future__ import annotations

import math

import pytest

from autopilot.control.common import (
    CommandFilter,
    moments_from_angular_accel,
    saturate_inputs,
    sig,
    sig_deriv,
    thrust_attitude_from_accel,
    thrust_axis,
)


@pytest.mark.parametrize("x", [-2.0, -0.3, 0.0, 1e-4, 0.7, 3.0])
def test_sig_is_signed_power(x):
    a = 0.8
    assert sig(x, a) == pytest.approx(math.copysign(abs(x) ** a, x), abs=0.0)
    assert sig(-x, a) == -sig(x, a)


@pytest.mark.parametrize("x", [-1.5, -0.2, 0.05, 0.9])
def test_sig_deriv_matches_finite_difference_away_from_zero(x):
    a, eps, h = 0.8, 1e-3, 1e-6
    fd = (sig(x + h, a) - sig(x - h, a)) / (2 * h)
    # the regularisation's relative error is (eps/x)^2 (1-a)/2 to first order
    rel = 1.1 * (eps / x) ** 2 * (1.0 - a) / 2.0 + 1e-8
    assert sig_deriv(x, a, eps) == pytest.approx(fd, rel=rel)


def test_sig_deriv_is_bounded_at_zero():
    a, eps = 0.8, 1e-3
    assert sig_deriv(0.0, a, eps) == pytest.approx(a * eps ** (a - 1.0))
    assert math.isfinite(sig_deriv(0.0, a, eps))


@pytest.mark.parametrize(
    "ua,psi",
    [
        ((0.0, 0.0, 9.81), 0.0),
        ((1.0, -2.0, 9.0), 1.0472),
        ((-3.0, 0.5, 7.0), -2.5),
        ((0.4, 0.3, 12.0), 3.0),
    ],
)
def test_extracted_attitude_points_thrust_along_ua(ua, psi):
    m = 0.8
    u1, phi, theta, *_ = thrust_attitude_from_accel(*ua, psi, m, 0.5)
    n = math.sqrt(sum(c * c for c in ua))
    assert u1 == pytest.approx(m * n)
    r3 = thrust_axis(phi, theta, psi)
    for i in range(3):
        assert r3[i] * n == pytest.approx(ua[i], abs=1e-9)


def test_vertical_floor_and_tilt_limit():
    *_, uz = thrust_attitude_from_accel(5.0, 0.0, -3.0, 0.0, 0.8, 0.5)
    assert uz == 0.5  # a downward demand is floored
    _, phi, theta, ux, uy, uz = thrust_attitude_from_accel(
        5.0, 5.0, 9.81, 0.3, 0.8, 0.5, math.radians(20)
    )
    tilt = math.acos(thrust_axis(phi, theta, 0.3)[2])
    assert tilt == pytest.approx(math.radians(20), abs=1e-9)
    assert math.atan2(uy, ux) == pytest.approx(math.pi / 4)  # direction kept, magnitude cut


def test_saturate_inputs_limits():
    assert saturate_inputs((12.0, -9.0, 3.0, 8.5), 0.0, 9.0, 8.0) == (9.0, -8.0, 3.0, 8.0)
    assert saturate_inputs((-1.0, 0.0, 0.0, 0.0), 0.0, 9.0, 8.0)[0] == 0.0


def test_moments_invert_the_nominal_rotational_model():
    J, l = (0.01, 0.02, 0.03), 0.2
    om = (0.5, -1.0, 2.0)
    acc = (3.0, -4.0, 1.0)
    s = moments_from_angular_accel(acc, om, J, l)
    jw = (J[0] * om[0], J[1] * om[1], J[2] * om[2])
    cross = (
        om[1] * jw[2] - om[2] * jw[1],
        om[2] * jw[0] - om[0] * jw[2],
        om[0] * jw[1] - om[1] * jw[0],
    )
    torque = (l * s[0], l * s[1], s[2])
    om_dot = [(torque[i] - cross[i]) / J[i] for i in range(3)]
    assert om_dot == pytest.approx(list(acc))


def test_command_filter_exact_step_response_and_derivatives():
    """Critically damped: x(t) = u (1 - (1 + w t) e^{-w t}) from rest at 0."""
    w, dt = 50.0, 0.001
    f = CommandFilter(w, 1.0)
    f.output(0.0)  # start at 0, at rest
    xs, vs = [], []
    for k in range(200):
        x, v, acc = f.output(1.0)
        xs.append(x)
        vs.append(v)
        t = k * dt
        assert x == pytest.approx(1.0 - (1.0 + w * t) * math.exp(-w * t), abs=1e-12)
        assert v == pytest.approx(w * w * t * math.exp(-w * t), abs=1e-9)
        assert acc == pytest.approx(w * w * (1.0 - w * t) * math.exp(-w * t), abs=1e-7)
        f.advance(1.0, dt)
    assert xs[-1] == pytest.approx(1.0, abs=1e-3)


def test_command_filter_starts_at_first_command_without_jump():
    f = CommandFilter(50.0, 1.0)
    assert f.output(0.7) == (0.7, 0.0, 0.0)
