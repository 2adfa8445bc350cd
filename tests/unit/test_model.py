"""The plant's physics: closed-form cases, the paper's terms, kinematics options, RK4 order,
saturation, ground contact, determinism."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from quadsil import frames
from simplant import model
from simplant.config import GroundParams, Scenario, UncertaintyParams, VehicleParams
from simplant.plant import Plant

M, G, J, L = 0.8, 9.81, 0.01567, 0.2
HOVER = (M * G, 0.0, 0.0, 0.0)


def scenario(**changes) -> Scenario:
    return dataclasses.replace(Scenario(), **changes)


def run(plant: Plant, u, t_end: float, dt: float = 0.004):
    n = round(t_end / dt)
    st = plant.state
    for _ in range(n):
        st = plant.step(u, dt)
    return st


# --- closed-form motions ---------------------------------------------------------------------
def test_free_fall_is_exact_parabola():
    p = Plant(scenario=scenario(), ideal=True)
    st = run(p, (0.0, 0.0, 0.0, 0.0), 1.0)
    assert st.t_s == pytest.approx(1.0, abs=1e-12)
    # RK4 integrates a constant acceleration exactly
    assert st.position_m == pytest.approx((2.0, 1.0, -0.5 * G), abs=1e-9)
    assert st.velocity_mps == pytest.approx((0.0, 0.0, -G), abs=1e-9)
    assert st.accel_mps2 == pytest.approx((0.0, 0.0, -G), abs=1e-12)


@pytest.mark.parametrize("psi_deg", [0.0, 60.0, -135.0])
def test_hover_equilibrium_holds_position(psi_deg):
    sc = scenario(initial=dataclasses.replace(Scenario().initial, euler_deg=(0.0, 0.0, psi_deg)))
    p = Plant(scenario=sc, ideal=True)
    st = run(p, HOVER, 5.0)
    assert st.position_m == pytest.approx((2.0, 1.0, 0.0), abs=1e-9)
    assert st.velocity_mps == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    assert st.euler_rad == pytest.approx((0.0, 0.0, math.radians(psi_deg)), abs=1e-12)
    # ideal: the scenario's uncertainty and disturbance are gone
    assert st.d_t_mps2 == st.d_tau_radps2 == st.delta_xi_mps2 == st.delta_eta_radps2 == (0, 0, 0)


@pytest.mark.parametrize("kinematics", ["paper", "rigid_body"])
def test_constant_moments_give_predicted_angular_acceleration(kinematics):
    veh = VehicleParams(kinematics=kinematics)
    p = Plant(veh, scenario(), ideal=True)
    u4, t = 0.05, 0.5
    st = run(p, (M * G, 0.0, 0.0, u4), t)
    # isotropic J: Omega x J Omega = 0, so yaw: r_dot = u4 / Jz exactly
    assert st.omega_radps[2] == pytest.approx(u4 / J * t, rel=1e-9)
    assert st.euler_rad[2] == pytest.approx(0.5 * u4 / J * t * t, rel=1e-9)
    assert st.euler_rad[:2] == pytest.approx((0.0, 0.0), abs=1e-12)
    # roll: p_dot = l u2 / Jx (the arm length enters through L = diag(l, l, 1))
    p.reset()
    u2, t = 0.01, 0.2
    st = run(p, (M * G, u2, 0.0, 0.0), t)
    assert st.omega_radps[0] == pytest.approx(L * u2 / J * t, rel=1e-9)


def test_gyroscopic_term_kept_for_anisotropic_inertia():
    jx, jy, jz = 0.01, 0.02, 0.03
    p = model.ModelParams(jx=jx, jy=jy, jz=jz)
    s = (0.0,) * 9 + (1.0, 2.0, 3.0)
    d = model.derivative_paper(s, (0.0, 0.0, 0.0, 0.0), p, (0, 0, 0), (0, 0, 0))
    w = np.array([1.0, 2.0, 3.0])
    jw = np.array([jx, jy, jz]) * w
    expected = -np.cross(w, jw) / np.array([jx, jy, jz])
    assert d[9:] == pytest.approx(tuple(expected), rel=1e-12)


def test_thrust_axis_is_third_column_of_frames_rotation():
    for phi, th, psi in np.random.default_rng(1).uniform(-1.2, 1.2, (20, 3)):
        r = frames.rotmat_internal(phi, th, psi)
        assert model.thrust_axis(phi, th, psi) == pytest.approx((r[0][2], r[1][2], r[2][2]))


# --- the paper's uncertainty and disturbance terms -------------------------------------------
def test_paper_terms_enter_the_derivative_exactly_as_written():
    p = Plant(scenario=scenario(), seed=3)
    pos, vel, eta, om = (1.5, -2.0, -3.0), (0.1, 0.2, 0.3), (0.2, -0.1, 1.0), (0.3, 0.2, -0.1)
    u = (8.0, 0.5, -0.25, 0.1)
    for _ in range(3):
        p.step(u, 0.25)
    p.set_state(position_m=pos, velocity_mps=vel, euler_rad=eta, omega_radps=om)
    st = p.state
    t = st.t_s
    assert t == pytest.approx(0.75)
    kd, ke = 0.01, 0.012
    assert st.delta_xi_mps2 == pytest.approx(tuple(kd * x / M for x in pos), rel=1e-12)
    assert st.delta_eta_radps2 == pytest.approx(tuple(ke * a / J for a in eta), rel=1e-12)
    assert st.d_t_mps2 == pytest.approx((math.sin(t),) * 3, rel=1e-12)
    assert st.d_tau_radps2 == pytest.approx((4 * math.sin(t),) * 3, rel=1e-12)
    r = np.array(frames.rotmat_internal(*eta))
    beta_dot = r @ [0, 0, u[0]] / M - [0, 0, G] + np.array(st.delta_xi_mps2) + st.d_t_mps2
    assert st.accel_mps2 == pytest.approx(tuple(beta_dot), rel=1e-12)
    sd = model.derivative_paper((*pos, *vel, *eta, *om), u, p.params, st.d_t_mps2, st.d_tau_radps2)
    omega_dot = np.array([L * u[1], L * u[2], u[3]]) / J + st.delta_eta_radps2 + st.d_tau_radps2
    assert sd[9:] == pytest.approx(tuple(omega_dot), rel=1e-12)
    assert sd[6:9] == pytest.approx(om)  # eta_dot = Omega, literally
    assert st.lumped_force_mps2 == pytest.approx(tuple(np.add(st.d_t_mps2, st.delta_xi_mps2)))
    with pytest.raises(TypeError):
        p.set_state(attitude=(0, 0, 0))


def test_paper_disturbance_integrates_to_its_closed_form():
    # u1 = 0 decouples translation from attitude: beta(T) = (1 - cos T) - g T e3,
    # Omega(T) = 4 (1 - cos T), eta(T) = 4 (T - sin T)
    sc = scenario(uncertainty=UncertaintyParams(enabled=False))
    p = Plant(scenario=sc)
    T = 2.0
    st = run(p, (0.0, 0.0, 0.0, 0.0), T, dt=0.01)
    c = 1.0 - math.cos(T)
    assert st.velocity_mps == pytest.approx((c, c, c - G * T), abs=1e-9)
    assert st.omega_radps == pytest.approx((4 * c,) * 3, abs=1e-9)
    assert st.euler_rad == pytest.approx((4 * (T - math.sin(T)),) * 3, abs=1e-9)


def test_position_uncertainty_grows_like_cosh():
    # Delta(xi) = k_d x / m alone: x'' = (k_d/m) x, so x = x0 cosh(sqrt(k_d/m) t)
    sc = scenario(disturbance=dataclasses.replace(Scenario().disturbance, model="off"))
    p = Plant(scenario=sc)
    T = 3.0
    st = run(p, HOVER, T)
    w = math.sqrt(0.01 / M)
    assert st.position_m[0] == pytest.approx(2.0 * math.cosh(w * T), rel=1e-10)
    assert st.position_m[1] == pytest.approx(1.0 * math.cosh(w * T), rel=1e-10)


# --- kinematics options ----------------------------------------------------------------------
def _pair(eta0_deg, omega0, u, t_end):
    ini = dataclasses.replace(Scenario().initial, euler_deg=eta0_deg, omega_radps=omega0)
    out = []
    for kin in ("paper", "rigid_body"):
        p = Plant(VehicleParams(kinematics=kin), scenario(initial=ini), ideal=True)
        out.append(run(p, u, t_end))
    return out


def test_kinematics_agree_at_small_angles():
    om = (0.02, -0.01, 0.03)
    a, b = _pair((0.5, 0.5, 0.0), om, HOVER, 0.2)
    moved = np.abs(np.array(a.euler_rad) - np.radians([0.5, 0.5, 0.0]))
    diff = np.abs(np.subtract(a.euler_rad, b.euler_rad))
    # W(eta) - I = O(angle): the difference is about angle * rate * t, far below the motion
    bound = math.radians(0.6) * max(map(abs, om)) * 0.2 * 2
    assert diff.max() < bound
    assert diff.max() < 0.05 * moved.max()
    assert np.allclose(a.position_m, b.position_m, atol=1e-6)


def test_kinematics_differ_as_predicted_at_large_angles():
    phi, th, r = math.radians(40.0), math.radians(30.0), 0.5
    a, b = _pair((40.0, 30.0, 0.0), (0.0, 0.0, r), HOVER, 0.004)
    # paper: eta_dot = Omega, only yaw moves; rigid body: eta_dot = W(eta) Omega
    assert a.euler_rate_radps == pytest.approx((0.0, 0.0, r), abs=1e-12)
    expected = (
        math.cos(phi) * math.tan(th) * r,
        -math.sin(phi) * r,
        math.cos(phi) / math.cos(th) * r,
    )
    assert b.euler_rate_radps == pytest.approx(expected, rel=1e-2)
    assert b.euler_rad[0] - phi == pytest.approx(expected[0] * 0.004, rel=1e-2)
    # body rates reported for the paper model are W^-1 eta_dot (what a gyro would see)
    wb = model.body_rates_from_euler_rates(phi, th, (0.0, 0.0, r))
    assert a.body_rate_radps == pytest.approx(wb, rel=1e-6)
    assert b.body_rate_radps == b.omega_radps


def test_euler_kinematics_inverse():
    for phi, th in np.random.default_rng(2).uniform(-1.3, 1.3, (20, 2)):
        w = (0.3, -0.2, 0.7)
        eta_dot = model.euler_rates_from_body_rates(phi, th, w)
        assert model.body_rates_from_euler_rates(phi, th, eta_dot) == pytest.approx(w)
        wm = np.array(model.euler_kinematics(phi, th))
        assert tuple(wm @ w) == pytest.approx(eta_dot)


# --- integrator ------------------------------------------------------------------------------
@pytest.mark.parametrize("kinematics", ["paper", "rigid_body"])
def test_rk4_converges_at_fourth_order(kinematics):
    ini = dataclasses.replace(
        Scenario().initial, euler_deg=(20.0, -15.0, 30.0), omega_radps=(1.0, -0.5, 0.8)
    )
    sc = scenario(initial=ini, physics_rate_hz=1000.0)
    veh = VehicleParams(kinematics=kinematics, inertia_kgm2=(0.012, 0.015, 0.02))
    u, T = (8.5, 0.02, -0.03, 0.01), 1.0

    def final(rate):
        p = Plant(veh, sc, physics_rate_hz=rate)
        st = p.step(u, T)
        return np.array((*st.position_m, *st.velocity_mps, *st.euler_rad, *st.omega_radps))

    ref = final(3200.0)
    errs = [np.abs(final(r) - ref).max() for r in (25.0, 50.0, 100.0)]
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    for q in ratios:
        assert 12.0 < q < 20.0, (errs, ratios)


def test_step_must_be_a_multiple_of_the_physics_period():
    p = Plant(scenario=scenario())
    with pytest.raises(ValueError, match="multiple"):
        p.step(HOVER, 0.0015)
    with pytest.raises(ValueError):
        p.step(HOVER, 0.0)
    assert Plant(physics_rate_hz=500.0).substeps(0.004) == 2
    p.step(HOVER, 0.004)
    assert p.t_s == pytest.approx(0.004, abs=1e-15)


# --- saturation ------------------------------------------------------------------------------
def test_saturation_applied_whatever_is_commanded_and_both_logged():
    p = Plant(scenario=scenario(), ideal=True)
    rng = np.random.default_rng(7)
    for cmd in [*rng.uniform(-50, 50, (200, 4)), (math.nan, math.inf, -math.inf, 1.0)]:
        st = p.step(tuple(cmd), 0.001)
        u1, u2, u3, u4 = st.u_applied
        assert 0.0 <= u1 <= 9.0
        assert all(abs(v) <= 8.0 for v in (u2, u3, u4))
        for c, a, lim in zip(cmd, st.u_applied, (9.0, 8.0, 8.0, 8.0), strict=True):
            if math.isfinite(c):
                lo = 0.0 if lim == 9.0 else -lim
                assert a == min(max(c, lo), lim)
            else:
                assert a == 0.0
    assert math.isnan(st.u_commanded[0])
    p.reset()
    st = p.step((20.0, 0.0, 0.0, 0.0), 0.001)
    assert st.u_commanded[0] == 20.0 and st.u_applied[0] == 9.0
    assert st.accel_mps2[2] == pytest.approx(9.0 / M - G)


# --- ground ----------------------------------------------------------------------------------
def hover_scenario(**ground) -> Scenario:
    ini = dataclasses.replace(Scenario().initial, position_m=(0.0, 0.0, 0.0))
    return scenario(
        initial=ini,
        ground=GroundParams(enabled=True, **ground),
        uncertainty=UncertaintyParams(enabled=False),
        disturbance=dataclasses.replace(Scenario().disturbance, model="off"),
    )


def test_ground_holds_the_vehicle_below_weight_and_releases_above():
    p = Plant(scenario=hover_scenario(), ideal=True)
    assert p.state.on_ground
    st = run(p, (0.9 * M * G, 0.0, 0.0, 0.3), 2.0)
    assert st.on_ground
    assert st.position_m == (0.0, 0.0, 0.0) and st.velocity_mps == (0.0, 0.0, 0.0)
    assert st.accel_mps2 == (0.0, 0.0, 0.0) and st.euler_rad == (0.0, 0.0, 0.0)
    t0 = st.t_s
    st = run(p, (9.0, 0.0, 0.0, 0.0), 1.0)
    assert not st.on_ground
    assert st.position_m[2] == pytest.approx(0.5 * (9.0 / M - G) * (st.t_s - t0) ** 2, rel=1e-6)
    # thrust cut: falls back, lands, never goes through, rests
    zmin = 1.0
    for _ in range(1000):
        st = p.step((0.0, 0.0, 0.0, 0.0), 0.004)
        zmin = min(zmin, st.position_m[2])
    assert zmin >= 0.0
    assert st.on_ground and st.velocity_mps == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("thrust_frac", [0.5, 1.001])  # stays down; lifts off at once
def test_touchdown_delta_v_reaches_the_imu_even_when_it_lifts_off_within_the_step(thrust_frac):
    # The accelerometer must integrate to the true change of velocity across a touchdown
    # (the IMU is the estimator's only news of it): also when thrust near m g lifts the
    # vehicle off again before the 4 ms step ends (the step's end state then says
    # "flying"; the 0.5 m/s stop used to go unreported and the estimate sank through the
    # ground).
    p = Plant(scenario=hover_scenario(), ideal=True)
    p.set_state(position_m=(0.0, 0.0, 0.003), velocity_mps=(0.0, 0.0, -0.5))
    v0, dt, integral = p.state.velocity_mps[2], 0.004, 0.0
    touched = False
    for _ in range(50):  # 0.2 s: the touchdown and all of its reporting
        st = p.step((thrust_frac * M * G, 0.0, 0.0, 0.0), dt)
        integral += st.accel_mps2[2] * dt
        touched = touched or st.velocity_mps[2] > -0.4
    assert touched
    assert integral == pytest.approx(st.velocity_mps[2] - v0, abs=0.01)


def test_ground_plane_height_and_disturbance_pushing_down():
    sc = hover_scenario(height_m=1.5)
    sc = dataclasses.replace(sc, initial=dataclasses.replace(sc.initial, position_m=(0, 0, 1.5)))
    # the paper's D_t, no D_tau (so the thrust stays vertical)
    dist = dataclasses.replace(Scenario().disturbance, torque_amplitude_radps2=(0.0, 0.0, 0.0))
    sc = dataclasses.replace(sc, disturbance=dist)
    p = Plant(scenario=sc)
    # hover thrust + D_t z = sin t: at t = 0 the net push is 0 (stays), from the first
    # substep h on it is up, so z - 1.5 = int_h^t (cos h - cos s) ds
    st = run(p, HOVER, 0.5)
    assert not st.on_ground
    h, t = p.physics_period_s, 0.5
    lifted = (t - h) * math.cos(h) - math.sin(t) + math.sin(h)
    assert st.position_m[2] - 1.5 == pytest.approx(lifted, rel=1e-8)
    p.reset()
    st = run(p, (0.5 * M * G, 0.0, 0.0, 0.0), 3.0)
    assert st.on_ground and st.position_m[2] == 1.5


# --- determinism -----------------------------------------------------------------------------
def _trace(p: Plant, n: int = 300):
    out = []
    for i in range(n):
        st = p.step((M * G + 0.3 * math.sin(i / 30), 0.01, -0.01, 0.002), 0.004)
        fr = p.sample_sensors()
        out.append((st, fr))
    return out


def test_seeded_runs_repeat_and_seeds_differ():
    a = Plant.from_files(scenario="gust", seed=5)
    b = Plant.from_files(scenario="gust", seed=5)
    c = Plant.from_files(scenario="gust", seed=6)
    ta, tb, tc = _trace(a), _trace(b), _trace(c)
    assert ta == tb
    assert ta != tc
    a.reset()
    assert _trace(a) == ta
    assert any(st.on_ground is False for st, _ in ta)  # the gust scenario does lift off


def test_written_out_paper_rk4_is_bit_identical_to_rk4_step():
    """simplant.rk4_paper (the plant's hot path) against rk4_step(derivative_paper): the same
    floats to the last bit, with and without the disturbance, for an anisotropic inertia and
    random states, inputs and times."""
    from simplant.rk4_paper import make_rk4_paper

    rng = np.random.default_rng(7)
    plant = Plant.from_files(scenario="paper", seed=1)
    p = dataclasses.replace(plant.params, jx=0.011, jy=0.017, jz=0.023)
    fast = make_rk4_paper(p)
    assert model.rk4_fn(p).__qualname__.startswith("make_rk4_paper")  # the plant uses it
    for i in range(500):
        s = tuple(float(v) for v in rng.uniform(-3.0, 3.0, 12))
        u = tuple(float(v) for v in rng.uniform(-9.0, 9.0, 4))
        t, h = float(rng.uniform(0.0, 20.0)), 0.001
        dist = plant._dist if i % 2 else None
        want = model.rk4_step(model.derivative_paper, s, u, p, t, h, dist)
        got = fast(s, u, t, h, dist)
        assert [v.hex() for v in got] == [v.hex() for v in want]
