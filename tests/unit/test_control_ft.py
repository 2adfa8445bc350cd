"""The finite-time controller in closed loop with simplant's paper model (true state)."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest

from autopilot.control import make_controller
from autopilot.control.common import sig
from autopilot.control.params import ControlParams, load_params
from autopilot.trajectory import make_trajectory
from autopilot.types import Reference, VehicleState
from experiments.closed_loop import run_closed_loop
from quadsil.tomlconfig import ConfigError
from simplant.config import Scenario, load_scenario
from simplant.plant import Plant

DT = 0.001
P = ControlParams()


def paper_plant() -> Plant:
    return Plant(None, load_scenario("paper"), seed=0)


@pytest.fixture(scope="module")
def paper_run():
    """The first 4 s of the paper's scenario: saturated transient, then tracking."""
    return run_closed_loop(make_controller("ft"), paper_plant(), make_trajectory("paper"), 4.0, DT)


def _within_limits(u: np.ndarray) -> bool:
    lim = P.limits
    return bool(
        np.all(u[:, 0] >= lim.thrust_min_n)
        and np.all(u[:, 0] <= lim.thrust_max_n)
        and np.all(np.abs(u[:, 1:]) <= lim.moment_max)
    )


def test_e1_closed_form_dynamics_along_a_run(paper_run):
    """e1_dot = e2 - k1 e1 - fa1 sig(e1), with beta and lambda as the controller has them.

    e1 = xi - xi_d - lambda1 and lambda1 advances by explicit Euler, so over one period
    e1[k+1] - e1[k] = (xi[k+1] - xi[k]) - (xi_d[k+1] - xi_d[k]) - dt lambda1_dot[k]. Replacing
    the two position increments by beta[k] dt and xi_d_dot[k] dt must leave the closed form to
    rounding; the raw finite difference differs from it by the second-order terms only,
    |beta_dot - xi_d_ddot| dt / 2."""
    r, it = paper_run, paper_run.internals
    g = P.ft
    a = 2 * g.Va - 1
    e1, e2 = it["e1"], it["e2"]
    fd = np.diff(e1, axis=0) / DT
    model = (
        e2[:-1]
        - np.array(g.k1) * e1[:-1]
        - np.array(g.fa1) * np.vectorize(lambda x: sig(x, a))(e1[:-1])
    )
    dxi = np.diff(r.position_m, axis=0) / DT - r.velocity_mps[:-1]
    dref = np.diff(r.ref_position_m, axis=0) / DT - r.ref_velocity_mps[:-1]
    exact = fd - dxi + dref
    assert np.max(np.abs(exact - model)) < 1e-8
    accel = np.max(np.abs(np.diff(r.velocity_mps, axis=0) / DT))
    bound = 0.5 * DT * (accel + 1.0)  # |xi_d_ddot| <= 1 m/s^2 on the paper's reference
    assert np.max(np.abs(fd - model)) <= bound
    assert np.max(np.abs(model)) > 0.5  # not a trivial run: e1 moves by O(1) m/s


def test_e3_closed_form_dynamics_along_a_run(paper_run):
    """e3_dot = e4 - m1 e3 - fa2 sig(e3) (attitude loop; Omega = eta_dot)."""
    it = paper_run.internals
    g = P.ft
    a = 2 * g.Va - 1
    e3, e4 = it["e3"], it["e4"]
    fd = np.diff(e3, axis=0) / DT
    model = (
        e4[:-1]
        - np.array(g.m1) * e3[:-1]
        - np.array(g.fa2) * np.vectorize(lambda x: sig(x, a))(e3[:-1])
    )
    err = np.abs(fd - model)
    # second order terms: eta_ddot and eta_d_ddot times dt/2; eta_ddot <= 8 l / J ~ 100 rad/s^2
    # (moments saturate), eta_d_ddot of the 50 rad/s command filter is larger in the first
    # tens of ms; after 0.2 s both are small and the bound is tight.
    late = paper_run.t_s[:-1] > 0.2
    assert np.max(err[late]) < 0.5 * DT * 300.0
    assert np.max(np.abs(model[late])) > 0.05


def test_applied_inputs_never_exceed_limits_and_commanded_do(paper_run):
    assert _within_limits(paper_run.u_applied)
    assert not _within_limits(paper_run.u_commanded)  # the transient does ask for more


def test_auxiliary_states_are_driven_only_by_saturation(paper_run):
    it, r = paper_run.internals, paper_run
    sat = np.any(r.u_commanded != r.u_applied, axis=1)
    first_sat = int(np.argmax(sat))
    assert sat.any()
    for k in ("lambda1", "lambda2", "lambda3", "lambda4"):
        assert np.all(it[k][: first_sat + 1] == 0.0)
    assert np.max(np.abs(it["lambda2"])) > 1e-3


def _hover_run(traj, duration_s, params=None):
    """Start exactly on the reference at rest, no disturbances: nothing should saturate."""
    sc = dataclasses.replace(
        Scenario(),
        initial=dataclasses.replace(Scenario().initial, position_m=traj.sample(0.0).position_m),
    )
    plant = Plant(None, sc, seed=0, ideal=True)
    return run_closed_loop(make_controller("ft", params=params), plant, traj, duration_s, DT)


def test_auxiliary_states_stay_zero_while_nothing_saturates():
    traj = make_trajectory("line", start_m=(0.5, 0.0, 2.0), end_m=(1.5, 0.5, 2.5), duration_s=4.0)
    r = _hover_run(traj, 4.0)
    assert np.all(r.u_commanded == r.u_applied)
    for k in ("lambda1", "lambda2", "lambda3", "lambda4"):
        assert np.all(r.internals[k] == 0.0), k
    assert np.max(r.position_error_m) < 0.05


def test_reset_makes_runs_identical():
    c = make_controller("ft")
    a = run_closed_loop(c, paper_plant(), make_trajectory("paper"), 0.5, DT)
    b = run_closed_loop(c, paper_plant(), make_trajectory("paper"), 0.5, DT)
    assert np.array_equal(a.u_commanded, b.u_commanded)
    assert np.array_equal(a.internals["W1_norm"], b.internals["W1_norm"])


def test_ablation_switches_remove_their_component():
    base = load_params()
    ab = dataclasses.replace(base.ft.ablation, network=False, observers=False)
    p = dataclasses.replace(base, ft=dataclasses.replace(base.ft, ablation=ab))
    r = run_closed_loop(
        make_controller("ft", params=p), paper_plant(), make_trajectory("paper"), 1.0, DT
    )
    assert np.all(r.internals["D_t_hat"] == 0.0) and np.all(r.internals["D_tau_hat"] == 0.0)
    assert np.all(r.internals["W1_norm"] == 0.0) and np.all(r.internals["nn2"] == 0.0)
    ab = dataclasses.replace(base.ft.ablation, auxiliary=False)
    p = dataclasses.replace(base, ft=dataclasses.replace(base.ft, ablation=ab))
    r = run_closed_loop(
        make_controller("ft", params=p), paper_plant(), make_trajectory("paper"), 1.0, DT
    )
    assert np.all(r.internals["lambda2"] == 0.0)
    assert _within_limits(r.u_applied)


def test_tilt_limit_bounds_the_commanded_tilt():
    base = load_params()
    p = dataclasses.replace(base, limits=dataclasses.replace(base.limits, tilt_max_deg=20.0))
    r = run_closed_loop(
        make_controller("ft", params=p), paper_plant(), make_trajectory("paper"), 2.0, DT
    )
    phi, theta = r.internals["phi_d_raw"], r.internals["theta_d_raw"]
    tilt = np.arccos(np.cos(phi) * np.cos(theta))
    assert np.max(tilt) <= math.radians(20.0) + 1e-9
    free = run_closed_loop(make_controller("ft"), paper_plant(), make_trajectory("paper"), 2.0, DT)
    free_tilt = np.arccos(
        np.cos(free.internals["phi_d_raw"]) * np.cos(free.internals["theta_d_raw"])
    )
    assert np.max(free_tilt) > math.radians(40.0)  # off by default: the paper's demand tilts far


@pytest.mark.parametrize("name", ["pid", "smc"])
def test_baselines_respect_limits_and_track(name):
    c = make_controller(name)
    r = run_closed_loop(c, paper_plant(), make_trajectory("paper"), 8.0, DT)
    assert _within_limits(r.u_applied)
    bound = 0.05
    if name == "pid":
        # the tuned PID is a slow linear loop: its steady error is its response to the paper's
        # D_t = 1 m/s^2 at 1 rad/s per axis, |e/d|(j1) = |j / ((ki - kd) + j (kp - 1))| (the
        # feedforward cancels the reference), times sqrt(3) axes; 1.5x for the uncertainty
        g = c.params.pid.position
        kp, ki, kd = g.kp[0], g.ki[0], g.kd[0]
        bound = 1.5 * math.sqrt(3.0) / abs(complex(ki - kd, kp - 1.0))
    assert np.max(r.position_error_m[r.t_s >= 6.0]) < bound


def test_step_output_is_plain_floats():
    c = make_controller("ft")
    out = c.update(
        0.0, VehicleState(position_m=(0.1, 0.0, 1.0)), Reference(position_m=(0.0, 0.0, 1.0)), DT
    )
    assert all(type(v) is float for v in out.u_commanded + out.u_applied)
    for key in (
        "e1",
        "e2",
        "e3",
        "e4",
        "lambda1",
        "lambda4",
        "D_t_hat",
        "D_tau_hat",
        "W1_norm",
        "phi_d",
    ):
        assert key in out.internals


def test_control_library_does_not_import_simplant():
    code = (
        "import sys; import autopilot.control, autopilot.control.finite_time, "
        "autopilot.control.pid, autopilot.control.smc, autopilot.trajectory; "
        "assert not any(m.startswith('simplant') for m in sys.modules), 'simplant imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_bad_gains_file_names_file_and_key(tmp_path):
    f = tmp_path / "g.toml"
    f.write_text("[ft]\nk1 = [1.0, -2.0, 1.0]\n")
    with pytest.raises(ConfigError, match=r"g\.toml: ft\.k1\[1\]"):
        load_params(f)
    f.write_text("[ft]\nkk = 1\n")
    with pytest.raises(ConfigError, match="unknown key"):
        load_params(f)
    with pytest.raises(ValueError, match="unknown controller"):
        make_controller("lqr")


def test_shipped_gains_are_the_paper_table():
    g = load_params().ft
    assert g == ControlParams().ft
    assert (g.k1, g.k2, g.m1, g.m2, g.L1, g.L2, g.Va) == (
        (2.0, 3.0, 1.3),
        (4.0, 3.0, 4.0),
        (20.0,) * 3,
        (30.0,) * 3,
        (5.0,) * 3,
        (30.0,) * 3,
        0.9,
    )
    assert load_params() == ControlParams()  # the TOML and the dataclass defaults agree


# sha256 of the FT controller's outputs on 400 random states and references (the paper's
# gains: every sig term on, errors of both signs), computed on the code before the sig powers
# were written into the update loops (commit 7d194b3): the loops must keep every bit.
FT_OUTPUT_DIGEST = "34e853d26d021bf4596405ee2a8db13ed80980c6c6f705ba4caa4829250c335b"


def test_ft_outputs_are_bit_identical_to_the_reference_digest():
    import hashlib
    import random
    import struct

    c = make_controller("ft")
    rnd = random.Random(19)
    h = hashlib.sha256()

    def v(s: float) -> tuple[float, float, float]:
        return (rnd.uniform(-s, s), rnd.uniform(-s, s), rnd.uniform(-s, s))

    for k in range(400):
        st = VehicleState(position_m=v(2.0), velocity_mps=v(1.5), euler_rad=v(0.4),
                          euler_rate_radps=v(1.0), body_rate_radps=v(1.0))  # fmt: skip
        ref = Reference(position_m=v(2.0), velocity_mps=v(1.0), accel_mps2=v(1.0),
                        yaw_rad=rnd.uniform(-3.0, 3.0))  # fmt: skip
        out = c.update(k * 0.002, st, ref, 0.002)
        h.update(struct.pack("<8d", *out.u_commanded, *out.u_applied))
        if k % 7:  # sometimes the next update() advances the states itself
            c.finish()
    assert h.hexdigest() == FT_OUTPUT_DIGEST
