"""The reference library: analytic derivatives, blends, waypoints."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.trajectory import TRAJECTORY_NAMES, make_trajectory
from autopilot.types import Reference, VehicleState

H = 1e-4

CASES = [
    ("paper", {}),
    ("line", {"start_m": (0, 0, 1), "end_m": (2, -1, 3), "duration_s": 4.0}),
    ("circle", {"radius_m": 1.5, "omega_radps": 0.7, "yaw_mode": "tangent"}),
    ("helix", {"radius_m": 1.0, "omega_radps": 0.5, "climb_mps": 0.2, "yaw_deg": 30}),
    ("figure8", {"a_m": 2.0, "b_m": 1.0, "omega_radps": 0.6, "yaw_mode": "tangent"}),
    ("waypoints", {"points_m": [(0, 0, 1), (1, 0, 1), (1, 1, 2), (0, 1, 1)], "speed_mps": 0.8}),
]


def _vec(r: Reference) -> np.ndarray:
    return np.array([*r.position_m, *r.velocity_mps, *r.accel_mps2, r.yaw_rad, r.yaw_rate_radps])


def _dvec(r: Reference) -> np.ndarray:
    return np.array(
        [*r.velocity_mps, *r.accel_mps2, *r.jerk_mps3, r.yaw_rate_radps, r.yaw_accel_radps2]
    )


@pytest.mark.parametrize("name,kw", CASES, ids=[c[0] for c in CASES])
def test_derivatives_match_central_differences(name, kw):
    traj = make_trajectory(name, **kw)
    for t in np.linspace(0.05, traj.duration_s - 0.05, 37):
        lo, hi = traj.sample(t - H), traj.sample(t + H)
        fd = (_vec(hi) - _vec(lo)) / (2 * H)
        if abs(hi.yaw_rad - lo.yaw_rad) > math.pi:  # tangent yaw wrapped between the samples
            continue
        ana = _dvec(traj.sample(t))
        # central differences are exact to O(H^2 * third derivative) ~ 1e-7 here
        assert fd == pytest.approx(ana, abs=2e-5), (name, t)


def test_paper_reference_is_the_papers():
    r = make_trajectory("paper").sample(2.0)
    assert r.position_m == pytest.approx((math.sin(2.0), math.cos(2.0), -0.6))
    assert r.yaw_rad == pytest.approx(math.radians(60.0))
    assert make_trajectory("paper").duration_s == 20.0


def test_line_is_rest_to_rest():
    tr = make_trajectory("line", start_m=(0, 0, 1), end_m=(3, 0, 1), duration_s=3.0)
    for t, p in ((0.0, (0, 0, 1)), (3.0, (3, 0, 1)), (10.0, (3, 0, 1))):
        r = tr.sample(t)
        assert r.position_m == pytest.approx(p)
        assert r.velocity_mps == pytest.approx((0, 0, 0)) and r.accel_mps2 == pytest.approx(
            (0, 0, 0)
        )
    # the minimum-jerk peak speed is 15/8 of the mean speed, at mid time
    assert tr.sample(1.5).velocity_mps[0] == pytest.approx(15 / 8 * 1.0)


def test_waypoints_pass_through_points_with_continuous_acceleration():
    pts = [(0, 0, 1), (2, 0, 1), (2, 2, 2), (0, 2, 1)]
    tr = make_trajectory("waypoints", points_m=pts, speed_mps=1.0)
    for tk, p in zip(tr.times_s, pts, strict=True):
        assert tr.sample(tk).position_m == pytest.approx(p, abs=1e-9)
    for tk in tr.times_s[1:-1]:
        a, b = tr.sample(tk - 1e-9), tr.sample(tk + 1e-9)
        assert _vec(a) == pytest.approx(_vec(b), abs=1e-6)
    end = tr.sample(tr.duration_s + 1.0)
    assert end.position_m == pytest.approx(pts[-1]) and end.velocity_mps == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("name,kw", CASES[:5], ids=[c[0] for c in CASES[:5]])
def test_blend_starts_at_the_start_and_joins_without_a_jump(name, kw):
    start = Reference(
        (3.0, -2.0, 0.5), (0.4, 0.1, -0.2), (0.1, 0.0, 0.3), yaw_rad=2.0, yaw_rate_radps=0.1
    )
    inner = make_trajectory(name, **kw)
    tr = make_trajectory(name, start=start, blend_s=2.5, **kw)
    r0 = tr.sample(0.0)
    assert r0.position_m == pytest.approx(start.position_m)
    assert r0.velocity_mps == pytest.approx(start.velocity_mps)
    assert r0.accel_mps2 == pytest.approx(start.accel_mps2)
    assert math.remainder(r0.yaw_rad - start.yaw_rad, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
    a, b = tr.sample(2.5 - 1e-9), inner.sample(2.5 + 1e-9)
    assert _vec(a)[:9] == pytest.approx(_vec(b)[:9], abs=1e-6)
    assert tr.sample(3.0) == inner.sample(3.0)
    # derivatives stay analytic inside the blend
    t = 1.2
    fd = (_vec(tr.sample(t + H)) - _vec(tr.sample(t - H))) / (2 * H)
    assert fd == pytest.approx(_dvec(tr.sample(t)), abs=2e-5)


def test_blend_from_a_vehicle_state():
    st = VehicleState(
        position_m=(1.0, 1.0, 1.0), velocity_mps=(0.2, 0.0, 0.0), euler_rad=(0, 0, 0.5)
    )
    tr = make_trajectory("hover", start=st, position_m=(0.0, 0.0, 2.0))
    assert tr.sample(0.0).position_m == pytest.approx(st.position_m)
    assert tr.sample(tr.duration_s).position_m == (0.0, 0.0, 2.0)


def test_factory_errors_and_names():
    assert set(TRAJECTORY_NAMES) >= {
        "paper",
        "hover",
        "step",
        "line",
        "circle",
        "helix",
        "figure8",
        "waypoints",
    }
    with pytest.raises(ValueError, match="unknown trajectory"):
        make_trajectory("spiral")
    with pytest.raises(TypeError):
        make_trajectory("circle", radius=1.0)
    with pytest.raises(ValueError):
        make_trajectory("waypoints", points_m=[(0, 0, 1)])


def test_step_jumps_once():
    tr = make_trajectory("step", start_m=(0, 0, 1), end_m=(1, 0, 1), t_step_s=2.0)
    assert tr.sample(1.999).position_m == (0, 0, 1) and tr.sample(2.0).position_m == (1, 0, 1)
