"""PID anti-windup and the SMC boundary layer."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from autopilot.control import make_controller
from autopilot.control.params import ControlParams, PIDAxes, SMCAxes
from autopilot.control.smc import smc_accel
from autopilot.trajectory import make_trajectory
from experiments.closed_loop import run_closed_loop
from simplant.config import load_scenario
from simplant.plant import Plant


def test_pid_integrators_hold_while_saturated_and_stay_clamped():
    # the former high-gain PID (triple poles at -5 and -15 rad/s): its transient saturates the
    # thrust for most of the first second, which the anti-windup must handle (the tuned,
    # slower [pid] of gains.toml saturates 17 % of it)
    base = ControlParams()
    pos = PIDAxes(kp=(75.0,) * 3, ki=(125.0,) * 3, kd=(15.0,) * 3, i_max=(2.0,) * 3)
    att = PIDAxes(kp=(675.0,) * 3, ki=(3375.0,) * 3, kd=(45.0,) * 3, i_max=(20.0,) * 3)
    pid = dataclasses.replace(base.pid, position=pos, attitude=att)
    c = make_controller("pid", params=dataclasses.replace(base, pid=pid))
    plant = Plant(None, load_scenario("paper"), seed=0)
    r = run_closed_loop(c, plant, make_trajectory("paper"), 5.0, 0.001)
    ipos = r.internals["i_pos"]
    thrust_sat = r.u_commanded[:, 0] != r.u_applied[:, 0]
    assert thrust_sat[:1000].mean() > 0.5  # the transient saturates the thrust
    # an integrator update at step k happens only if step k-1 was not saturated
    held = thrust_sat[:-1]
    assert np.all(ipos[1:][held] == ipos[:-1][held])
    assert np.any(ipos[1:][~held] != ipos[:-1][~held])
    assert np.all(np.abs(ipos) <= np.array(c.params.pid.position.i_max) + 1e-12)


def test_smc_boundary_layer_is_linear_inside_and_switching_outside():
    ax = SMCAxes(lam=(2.0,) * 3, k_lin=(3.0,) * 3, k_sw=(1.5,) * 3, phi=(0.1,) * 3)
    # inside |s| < phi: acc = ref_ddot - lam e_dot - (k_lin + k_sw / phi) s, continuous at s = 0
    for e, e_dot in ((0.01, 0.0), (-0.02, 0.03), (0.0, -0.05)):
        acc, s = smc_accel(e, e_dot, 0.0, ax, 0)
        assert abs(s) < 0.1
        assert acc == pytest.approx(-2.0 * e_dot - (3.0 + 15.0) * s)
    # outside the layer the switching term saturates at k_sw
    acc, s = smc_accel(1.0, 0.0, 0.0, ax, 0)
    assert acc == pytest.approx(-3.0 * s - 1.5)
    a1, _ = smc_accel(1e-9, 0.0, 0.0, ax, 0)
    a2, _ = smc_accel(-1e-9, 0.0, 0.0, ax, 0)
    assert abs(a1 - a2) < 1e-6  # no jump through s = 0 (no chattering from sign(s))
