"""quadsil.frames (ENU/FLU <-> NED/FRD, Euler, quaternions, geodetic) and the actuator
mapping of quadsil.wire, checked against independent matrix constructions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadsil import frames, wire

RNG = np.random.default_rng(12345)
# (x, y, z) world-axis permutation ENU -> NED, and FLU -> FRD, as matrices
T_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
T_FRD_FLU = np.diag([1.0, -1.0, -1.0])


def rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def random_eta(n: int, max_tilt: float = 1.4) -> np.ndarray:
    e = RNG.uniform(-1.0, 1.0, (n, 3))
    e[:, 0] *= max_tilt
    e[:, 1] *= max_tilt
    e[:, 2] *= math.pi
    return e


def test_vector_maps_are_the_axis_permutations_and_involutions():
    v = (1.0, 2.0, 3.0)
    assert frames.enu_to_ned(v) == (2.0, 1.0, -3.0)  # north = y_enu, east = x_enu, down = -z
    assert frames.flu_to_frd(v) == (1.0, -2.0, -3.0)
    for w in RNG.normal(size=(20, 3)):
        assert np.allclose(frames.ned_to_enu(frames.enu_to_ned(w)), w)
        assert np.allclose(frames.frd_to_flu(frames.flu_to_frd(w)), w)
        assert np.allclose(frames.enu_to_ned(w), T_NED_ENU @ w)
        assert np.allclose(frames.flu_to_frd(w), T_FRD_FLU @ w)


def test_rotmat_internal_is_rz_ry_rx():
    for phi, th, psi in random_eta(50):
        r = np.array(frames.rotmat_internal(phi, th, psi))
        assert np.allclose(r, rz(psi) @ ry(th) @ rx(phi), atol=1e-12)


def test_euler_closed_form_matches_the_conjugated_matrix():
    # R_ned_frd = T_ned_enu R_enu_flu T_flu_frd; its ZYX angles are the closed form
    for eta in random_eta(200):
        r_ned_frd = T_NED_ENU @ rz(eta[2]) @ ry(eta[1]) @ rx(eta[0]) @ T_FRD_FLU
        roll, pitch, yaw = frames.euler_internal_to_ned(eta)
        assert np.allclose(rz(yaw) @ ry(pitch) @ rx(roll), r_ned_frd, atol=1e-12)
        q = frames.quat_ned_frd_from_internal(eta)
        assert np.allclose(np.array(frames.quat_to_rotmat(q)), r_ned_frd, atol=1e-12)
        back = frames.internal_from_quat_ned_frd(q)
        assert np.allclose(back[:2], eta[:2], atol=1e-9)
        assert abs(frames.wrap_pi(back[2] - eta[2])) < 1e-9
        assert np.allclose(frames.euler_ned_to_internal((roll, pitch, yaw))[:2], eta[:2])


def test_heading_conventions():
    # internal psi = 0 faces east (x_enu); NED yaw measures from north, clockwise
    assert frames.euler_internal_to_ned((0.0, 0.0, 0.0))[2] == pytest.approx(math.pi / 2)
    assert frames.euler_internal_to_ned((0.0, 0.0, math.pi / 2))[2] == pytest.approx(0.0)
    # nose up: internal pitch about FLU +y (left) is negative; FRD pitch positive
    r = np.array(frames.rotmat_internal(0.0, -0.3, 0.0))
    assert (r @ [1, 0, 0])[2] > 0  # nose (body x) points up
    assert frames.euler_internal_to_ned((0.0, -0.3, 0.0))[1] == pytest.approx(0.3)


def test_quaternion_euler_round_trip_and_rotation():
    for roll, pitch, yaw in random_eta(100):
        q = frames.euler_to_quat(roll, pitch, yaw)
        assert math.isclose(sum(c * c for c in q), 1.0, rel_tol=1e-12)
        assert np.allclose(frames.quat_to_euler(q), (roll, pitch, yaw), atol=1e-9)
        assert np.allclose(
            np.array(frames.quat_to_rotmat(q)), rz(yaw) @ ry(pitch) @ rx(roll), atol=1e-12
        )
    with pytest.raises(ValueError):
        frames.quat_to_euler((0.0, 0.0, 0.0, 0.0))


def test_geodetic_round_trip_and_scale():
    home = frames.GeoOrigin()
    for ned in RNG.uniform(-5000.0, 5000.0, (50, 3)):
        lat, lon, alt = home.ned_to_geodetic(*ned)
        assert np.allclose(home.geodetic_to_ned(lat, lon, alt), ned, atol=1e-6)
    # one degree of latitude on the 6371 km sphere is 111194.93 m
    lat, lon, alt = home.ned_to_geodetic(frames.EARTH_RADIUS_M * math.pi / 180.0, 0.0, -10.0)
    assert lat == pytest.approx(home.lat_deg + 1.0, abs=1e-9)
    assert lon == pytest.approx(home.lon_deg, abs=1e-9)
    assert alt == pytest.approx(home.alt_m + 10.0)
    # east: longitude grows by 1/cos(lat) as fast, near home
    _, lon_e, _ = home.ned_to_geodetic(0.0, 100.0, 0.0)
    expected = math.degrees(100.0 / (frames.EARTH_RADIUS_M * math.cos(math.radians(home.lat_deg))))
    assert lon_e - home.lon_deg == pytest.approx(expected, rel=1e-6)


def test_actuator_mapping_round_trip_and_frd_signs():
    u = (4.5, 2.0, -4.0, 6.0)
    c = wire.controls_from_inputs(u)
    assert len(c) == 16
    # thrust / 9; roll moment keeps its sign; pitch and yaw flip (FLU y, z -> FRD -y, -z)
    assert c[:4] == pytest.approx([0.5, 0.25, 0.5, -0.75])
    back, bad = wire.inputs_from_controls(c)
    assert bad == 0
    assert back == pytest.approx(u)


def test_actuator_mapping_clamps_and_counts_non_finite():
    applied, bad = wire.inputs_from_controls([1.7, -3.0, float("nan"), float("inf")] + [0.0] * 12)
    assert bad == 2
    assert applied == pytest.approx((wire.THRUST_MAX_N, -wire.MOMENT_MAX, 0.0, 0.0))
    applied, _ = wire.inputs_from_controls([-0.5, 2.0, 2.0, -2.0])
    assert applied == pytest.approx((0.0, 8.0, -8.0, 8.0))
    c = wire.controls_from_inputs((100.0, -100.0, float("nan"), 100.0))
    assert c[:4] == pytest.approx([1.0, -1.0, 0.0, -1.0])
