"""The tuning's rules, without flying: the bounds say why a run is out, the search is seeded
and stays in its box, the same budget for every controller, the tuned FT goes to [ft_tuned]."""

from __future__ import annotations

import math

import pytest

from autopilot.control.params import ControlParams, FiniteTimeGains
from autopilot.control.registry import make_controller
from experiments import tuning

OK = {
    "diverged": False,
    "max_tilt_deg": 30.0,
    "thrust_saturated_fraction": 0.02,
    "altitude_loss_m": 0.1,
    "moment_activity": 0.002,
    "rms_position_error_m": 0.01,
}


def test_bounds_name_every_violation():
    b = tuning.BOUNDS
    assert b.violations(OK, activity_ref=0.001) == []
    bad = OK | {"diverged": True, "max_tilt_deg": 50.0, "thrust_saturated_fraction": 0.3,
                "altitude_loss_m": 2.0, "moment_activity": 0.01}  # fmt: skip
    why = b.violations(bad, activity_ref=0.001)
    assert [w.split()[0] for w in why] == ["diverged", "tilt", "thrust", "altitude", "moment"]
    assert b.violations(OK | {"max_tilt_deg": None}) == ["tilt None > 45"]
    ok, obj, why = tuning.score({"a": OK, "b": OK | {"rms_position_error_m": 0.03}})
    assert ok and obj == pytest.approx(0.02) and why == []
    ok, obj, _ = tuning.score({"a": OK | {"rms_position_error_m": math.nan}})
    assert not ok or obj == math.inf


@pytest.mark.parametrize("kind", ["ft", "pid", "smc"])
def test_candidates_are_seeded_and_inside_the_box(kind):
    space = tuning.SPACES[kind]
    a = tuning.global_candidates(space, 5, seed=3)
    assert a == tuning.global_candidates(space, 5, seed=3) != tuning.global_candidates(space, 5, 4)
    loc = tuning.local_candidates(space, space.incumbent, 4, seed=1, sigma=2.0)  # far steps
    for c in a + loc:
        assert set(c) == set(space.box)
        for k, (lo, hi) in space.box.items():
            assert lo * (1 - 1e-12) <= c[k] <= hi * (1 + 1e-12)
    # the incumbent builds the shipped structure: ft's is exactly the paper's table
    if kind == "ft":
        assert space.build(ControlParams(), space.incumbent).ft == FiniteTimeGains()


def test_tuned_ft_goes_to_its_own_table_and_controller():
    cand = dict(tuning.SPACES["ft"].incumbent, k_pos=2.0)
    p = tuning.tuned_params(ControlParams(), {"ft": cand})
    assert p.ft == FiniteTimeGains()  # the paper's gains stay the paper's
    assert p.ft_tuned.k1 == tuple(2.0 * k for k in FiniteTimeGains().k1)
    c = make_controller("ft_tuned", params=p)
    assert c.name == "ft_tuned" and c.params.ft == p.ft_tuned
    assert tuning.fair_params(p).limits.tilt_max_deg == tuning.TILT_LIMIT_DEG == 45.0


@pytest.mark.parametrize("a", [0.25, 1.0, 4.0])
def test_pid_gains_place_the_closed_loop_poles_the_search_names(a):
    """kd, kp, ki of pid_axes(w, ., a) are s^3 + kd s^2 + kp s + ki = (s + w)^2 (s + a w): the
    double integrator under PID has its poles where the search space says (a = 1: triple)."""
    import numpy as np

    w = 1.7
    g = tuning.pid_axes(w, 2.0, a)
    poles = np.sort_complex(np.roots([1.0, g.kd[0], g.kp[0], g.ki[0]]))
    want = np.sort_complex(np.array([-w, -w, -a * w], dtype=complex))
    assert np.allclose(poles, want, atol=1e-4 * w)  # a double root: sqrt(eps)-accurate
    # the box reaches the slow position loops that keep the 2 m start under 45 deg
    assert tuning.SPACES["pid"].box["w_pos"][0] <= 1.5
