"""Estimators on synthetic sensor streams from known trajectories (autopilot.estimation).

Tolerances come from the sensor noise: GPS 0.3 m / 0.05 m/s per fix at 10 Hz, so a filter that
averages ~10 fixes sits near 0.1 m / 0.03 m/s; the bounds below leave ~3x margin on the RMS
and allow the tails in the max.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from autopilot.estimation import (
    EstimatorParams,
    GpsMeasurement,
    ImuMeasurement,
    OdometryMeasurement,
    StateQuaternionMeasurement,
    load_params,
    make_estimator,
)
from autopilot.estimation.attitude import align
from autopilot.estimation.base import euler_rate_from_body_rate
from autopilot.estimation.params import DEFAULTS_FILE, EkfParams, HealthParams, OriginParams
from autopilot.estimation.synthetic import (
    SensorNoise,
    attitude_from_accel,
    circle,
    hover,
    quat_from_rotmat,
    stream,
)
from quadsil.frames import (
    GeoOrigin,
    euler_to_quat,
    internal_from_quat_ned_frd,
    ned_to_enu,
    quat_to_euler,
    quat_to_rotmat,
    rotmat_internal,
)
from quadsil.tomlconfig import ConfigError

HOME = GeoOrigin()


def params(**ekf) -> EstimatorParams:
    return EstimatorParams(origin=OriginParams(mode="configured"), ekf=EkfParams(**ekf))


def angle_between(q1, q2) -> float:
    d = abs(sum(a * b for a, b in zip(q1, q2, strict=True)))
    return 2.0 * math.acos(min(1.0, d))


def run(est, kin, duration_s, noise=None, seed=1, settle_s=10.0, fixed_rotmat=None, hook=None):
    """Feed a synthetic stream; errors (position m, velocity m/s, attitude rad) after settle_s,
    with truth in the internal frame (ENU) against est.state()."""
    ep, ev, ea = [], [], []
    for truth, imu, gps in stream(kin, duration_s, noise, seed, HOME, fixed_rotmat):
        if hook is not None:
            imu, gps = hook(truth, imu, gps)
        if imu is not None:
            est.on_imu(imu)
        if gps is not None:
            est.on_gps(gps)
        if truth.time_usec < settle_s * 1e6:
            continue
        s = est.state()
        ep.append(math.dist(s.position_m, ned_to_enu(truth.position_ned_m)))
        ev.append(math.dist(s.velocity_mps, ned_to_enu(truth.velocity_ned_mps)))
        q_est = euler_to_quat(*quat_to_euler(est.att.q))
        ea.append(angle_between(q_est, truth.q_ned_frd))
    return ep, ev, ea


def rms(x) -> float:
    return math.sqrt(sum(a * a for a in x) / len(x))


# --------------------------------------------------------------------------- interface/params
def test_measurements_are_frozen_and_slotted():
    m = GpsMeasurement(0, 47.0, 8.0, 500.0, (0.0, 0.0, 0.0), 0.3, 0.5, 3, 10)
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.lat_deg = 1.0  # type: ignore[misc]
    assert not hasattr(m, "__dict__")


def test_defaults_file_matches_dataclasses_and_factory_builds_each():
    assert load_params(DEFAULTS_FILE) == EstimatorParams()
    for name in ("ekf", "mocap", "truth"):
        est = make_estimator(name)
        assert est.name == name
        assert not est.health().valid and est.health().reason
    assert make_estimator(None, DEFAULTS_FILE).name == "ekf"
    with pytest.raises(ValueError, match="unknown estimator"):
        make_estimator("kalman")


def test_bad_estimator_file_names_file_key_and_problem(tmp_path: Path):
    f = tmp_path / "est.toml"
    f.write_text("[ekf]\natt_kp = -1.0\n")
    with pytest.raises(ConfigError, match=r"est\.toml: ekf\.att_kp: must be >= 0"):
        make_estimator("ekf", f)
    f.write_text("[health]\ngps_timeout = 1.0\n")
    with pytest.raises(ConfigError, match=r"health\.gps_timeout: unknown key"):
        load_params(f)


def test_euler_rate_is_w_times_body_rate():
    """eta_dot from W(eta) omega matches differentiating the Euler angles of R Exp(omega h)."""
    eta = (0.3, -0.4, 1.1)
    w = (0.2, -0.5, 0.7)  # body FLU rad/s
    h = 1e-6
    r = rotmat_internal(*eta)
    # R(t+h) = R (I + [w]x h): rotate the body axes
    wx = ((0.0, -w[2], w[1]), (w[2], 0.0, -w[0]), (-w[1], w[0], 0.0))
    r2 = [
        [r[i][j] + h * sum(r[i][k] * wx[k][j] for k in range(3)) for j in range(3)]
        for i in range(3)
    ]
    phi2 = math.atan2(r2[2][1], r2[2][2])
    th2 = -math.asin(r2[2][0])
    psi2 = math.atan2(r2[1][0], r2[0][0])
    numeric = ((phi2 - eta[0]) / h, (th2 - eta[1]) / h, (psi2 - eta[2]) / h)
    got = euler_rate_from_body_rate(eta, w)
    assert got == pytest.approx(numeric, abs=1e-4)
    assert euler_rate_from_body_rate((0, 0, 0.5), w) == pytest.approx(w)


# --------------------------------------------------------------------------- attitude
def test_hover_accel_gives_level_attitude_and_mag_gives_yaw():
    decl = math.radians(4.09)
    mag_ned = (0.21, 0.015, 0.43)
    for yaw_ned in (0.0, 0.7, -2.5, 3.0):
        rows = quat_to_rotmat(euler_to_quat(0.0, 0.0, yaw_ned))
        mag_frd = tuple(sum(rows[k][a] * mag_ned[k] for k in range(3)) for a in range(3))
        q = align((0.0, 0.0, -9.81), mag_frd, decl)  # type: ignore[arg-type]
        roll, pitch, yaw = quat_to_euler(q)
        assert abs(roll) < 1e-9 and abs(pitch) < 1e-9
        assert math.remainder(yaw - yaw_ned, 2 * math.pi) == pytest.approx(0.0, abs=1e-3)


@pytest.mark.parametrize(
    "rpy_deg", [(0.0, 0.0, 30.0), (25.0, 0.0, -120.0), (-15.0, 20.0, 170.0), (10.0, -30.0, 75.0)]
)
def test_static_rolled_yawed_attitude_is_recovered(rpy_deg):
    """On a stand (f = R^T (0, 0, -g)), with noise and biases: within 1 deg, internal frame."""
    rpy = tuple(math.radians(a) for a in rpy_deg)
    rows = quat_to_rotmat(euler_to_quat(*rpy))
    est = make_estimator("ekf", params())
    # the gyro bias (5 mrad/s) is learned within ~10 s (att_ki), then the error is noise
    _, _, ea = run(est, hover((0.0, 0.0, -1.0)), 15.0, settle_s=11.0, fixed_rotmat=rows)
    assert max(ea) < math.radians(1.0)
    phi, theta, psi = est.state().euler_rad
    want = internal_from_quat_ned_frd(euler_to_quat(*rpy))
    assert (phi, theta) == pytest.approx(want[:2], abs=math.radians(1.0))
    assert abs(math.remainder(psi - want[2], 2 * math.pi)) < math.radians(1.0)


def test_converges_from_a_wrong_initial_attitude():
    """Forced 30 deg roll / 60 deg yaw error at hover: the filter pulls it back (rate
    ~att_kp and mag_kp per second) and the position filter recovers."""
    est = make_estimator("ekf", params())
    done = {"wrong": False}

    def hook(truth, imu, gps):
        if not done["wrong"] and truth.time_usec >= 3_000_000:
            est.reset_attitude(euler_to_quat(math.radians(30), 0.0, 0.3 + math.radians(60)))
            done["wrong"] = True
        return imu, gps

    # heading time constant 1/mag_kp = 2.5 s: 60 deg -> < 1 deg takes ~ 4 time constants
    ep, _, ea = run(est, hover(yaw=0.3), 25.0, settle_s=3.0, hook=hook)
    assert math.degrees(ea[1]) > 50.0  # it really was wrong
    tail = ea[-2500:]  # the last 5 s
    assert max(tail) < math.radians(1.5)
    assert max(ep[-2500:]) < 0.35
    assert est.health().valid


# --------------------------------------------------------------------------- position/velocity
def test_hover_accuracy_with_noise_and_biases():
    est = make_estimator("ekf", params())
    ep, ev, ea = run(est, hover(), 30.0)
    assert rms(ep) < 0.15 and max(ep) < 0.35
    assert rms(ev) < 0.1 and max(ev) < 0.25
    # accelerometer bias 0.065 m/s^2 in body x/y is unobservable at hover: ~0.4 deg of tilt
    assert rms(ea) < math.radians(1.5) and max(ea) < math.radians(2.5)
    h = est.health()
    assert h.valid, h.reason
    assert 0.01 < h.position_std_m < 0.5 and h.velocity_std_mps < 0.3


def test_circle_accuracy():
    """2 m radius at 1 rad/s (2 m/s, 0.2 rad of tilt), nose along the velocity."""
    est = make_estimator("ekf", params())
    ep, ev, ea = run(est, circle(2.0, 1.0), 30.0)
    assert rms(ep) < 0.15 and max(ep) < 0.35
    assert rms(ev) < 0.1 and max(ev) < 0.25
    assert rms(ea) < math.radians(1.5) and max(ea) < math.radians(2.5)
    assert est.health().valid


def test_gps_delay_compensation():
    """Fast circle (4.5 m/s, 34 deg tilt), GPS 0.2 s late: compensating keeps the velocity
    error near the no-delay figure; ignoring the delay leaves |v| * omega * delay ~ 1.3 m/s."""
    noise = SensorNoise(gps_delay_s=0.2)
    kin = circle(3.0, 1.5)
    _, ev_comp, _ = run(make_estimator("ekf", params(gps_delay_s=0.2)), kin, 25.0, noise)
    _, ev_none, _ = run(make_estimator("ekf", params(gps_delay_s=0.0)), kin, 25.0, noise)
    assert rms(ev_comp) < 0.2
    assert rms(ev_none) > 3.0 * rms(ev_comp)


def test_origin_is_first_fix_unless_configured():
    est = make_estimator("ekf")
    run(est, hover((3.0, -2.0, -5.0)), 2.0, settle_s=0.0)
    o = est.origin
    assert o is not None
    # the first fix was at (3, -2, -5) NED plus noise
    n, e, d = HOME.geodetic_to_ned(o.lat_deg, o.lon_deg, o.alt_m)
    assert (n, e, d) == pytest.approx((3.0, -2.0, -5.0), abs=2.0)
    assert math.hypot(*est.state().position_m[:2]) < 1.5  # near the origin it chose
    est2 = make_estimator("ekf", params())
    assert est2.origin == HOME


# --------------------------------------------------------------------------- health
def test_gps_dropout_invalid_after_timeout_then_recovers():
    est = make_estimator("ekf", params())
    seen = {}

    def hook(truth, imu, gps):
        t = truth.time_usec * 1e-6
        if 10.0 <= t < 14.0:
            gps = None
            h = est.health()
            if t < 10.0 + 0.9:
                seen.setdefault("before", []).append(h.valid)
            elif t > 11.05:
                seen.setdefault("after", []).append((h.valid, h.reason, h.position_std_m))
        return imu, gps

    run(est, hover(), 16.0, hook=hook)
    assert all(seen["before"])
    after = seen["after"]
    assert not any(v for v, _, _ in after)
    assert "no GPS" in after[0][1]
    assert after[-1][2] > after[0][2]  # the position uncertainty grows while dead reckoning
    h = est.health()
    assert h.valid, h.reason


def test_no_imu_invalid_after_0_1_s_of_measurement_time():
    est = make_estimator("ekf", params())
    ticks = []

    def hook(truth, imu, gps):
        if truth.time_usec >= 5_000_000:
            imu = None  # the IMU stops; GPS still arrives and advances measurement time
            if gps is not None:
                ticks.append((truth.time_usec, est.health()))
        return imu, gps

    run(est, hover(), 6.0, settle_s=100.0, hook=hook)
    later = [h for t, h in ticks if t > 5_150_000]
    assert later and all(not h.valid and "no IMU" in h.reason for h in later)
    # the caller's clock counts too
    assert est.health(now_usec=9_000_000).reason.startswith("no IMU")


def test_nan_input_rejected_counted_estimate_stays_finite():
    est = make_estimator("ekf", params())
    nan = math.nan

    def hook(truth, imu, gps):
        k = truth.time_usec // 2000
        if k % 50 == 7:
            imu = dataclasses.replace(imu, accel_frd_mps2=(nan, 0.0, -9.8))
        if k % 50 == 17:
            imu = dataclasses.replace(imu, gyro_frd_radps=(0.0, math.inf, 0.0))
        if k % 50 == 27:
            imu = dataclasses.replace(imu, mag_frd_gauss=(nan, nan, nan))
        if gps is not None and k % 200 == 0:
            gps = dataclasses.replace(gps, lat_deg=nan)
        return imu, gps

    ep, ev, _ = run(est, hover(), 12.0, hook=hook)
    h = est.health()
    assert h.counters["rejected_nonfinite"] >= 3 * (6000 // 50) - 3
    assert all(math.isfinite(x) for x in est.state().position_m + est.state().euler_rad)
    assert h.valid, h.reason
    assert max(ep) < 0.35 and max(ev) < 0.25


def test_gps_jump_is_gated_then_reset_with_reason():
    """A 30 m GPS jump (a spoof, a glitch): rejected by the gate; after gate_fail_s of
    persistent rejection the estimate is reset to GPS and health says so for a while."""
    est = make_estimator("ekf", params())
    log = []

    def hook(truth, imu, gps):
        if gps is not None and truth.time_usec >= 10_000_000:
            n, e, d = HOME.geodetic_to_ned(gps.lat_deg, gps.lon_deg, gps.alt_m)
            lat, lon, _alt = HOME.ned_to_geodetic(n + 30.0, e, d)
            gps = dataclasses.replace(gps, lat_deg=lat, lon_deg=lon)
            log.append((truth.time_usec, est.health()))
        return imu, gps

    run(est, hover(), 14.0, settle_s=100.0, hook=hook)
    h = est.health()
    assert h.counters["rejected_gps_pos"] >= 5
    assert h.counters["resets"] >= 1
    assert abs(est.state().position_m[1] - 30.0) < 1.0  # north (ENU y) follows GPS now
    mid = [hh for t, hh in log if 11_200_000 < t < 11_900_000]
    assert mid and all(not hh.valid and "GPS" in hh.reason for hh in mid)
    assert log[0][1].valid and log[0][1].test_ratios["gps_pos"] <= 1.0


def test_time_jump_back_reinitialises():
    est = make_estimator("ekf", params())
    run(est, circle(), 4.0, settle_s=100.0)
    imu = next(iter(stream(hover(), 0.01, seed=2)))[1]
    est.on_imu(imu)  # t = 0 again: the plant restarted
    h = est.health()
    assert h.counters["time_jumps"] == 1
    assert not h.valid


def test_covariance_blowup_makes_invalid():
    # 7 s of dead reckoning at hover grow the position 1-sigma from ~0.05 m to ~0.25 m with the
    # accelerometer's process noise (0.005 m/s^2/rtHz + the manoeuvre term): 0.2 m is crossed
    hp = HealthParams(max_position_std_m=0.2, gps_timeout_s=30.0)
    est = make_estimator("ekf", EstimatorParams(origin=OriginParams(mode="configured"), health=hp))

    def hook(truth, imu, gps):
        return imu, (gps if truth.time_usec < 5_000_000 else None)

    run(est, hover(), 12.0, settle_s=100.0, hook=hook)
    h = est.health()
    assert not h.valid and "position std" in h.reason


# --------------------------------------------------------------------------- truth and mocap
def test_truth_uses_state_quaternion_through_the_origin():
    est = make_estimator("truth", params())
    rpy = (0.2, -0.1, 2.0)
    q = euler_to_quat(*rpy)
    lat, lon, alt = HOME.ned_to_geodetic(4.0, -3.0, -2.5)
    m = StateQuaternionMeasurement(
        1000, q, (0.1, 0.2, 0.3), lat, lon, alt, (1.0, 2.0, -0.5), (0.0, 0.0, -9.8)
    )
    est.on_state_quaternion(m)
    s = est.state()
    assert s.position_m == pytest.approx((-3.0, 4.0, 2.5), abs=1e-6)
    assert s.velocity_mps == pytest.approx((2.0, 1.0, 0.5))
    assert s.euler_rad == pytest.approx(internal_from_quat_ned_frd(q))
    assert s.body_rate_radps == pytest.approx((0.1, -0.2, -0.3))
    assert s.euler_rate_radps == pytest.approx(
        euler_rate_from_body_rate(s.euler_rad, s.body_rate_radps)
    )
    assert est.health().valid
    assert not est.health(now_usec=1000 + 200_000).valid
    est.on_state_quaternion(dataclasses.replace(m, time_usec=2000, lat_deg=math.nan))
    assert est.health().counters["rejected_nonfinite"] == 1
    assert est.state().position_m == pytest.approx((-3.0, 4.0, 2.5), abs=1e-6)


def test_mocap_fuses_odometry_with_imu():
    est = make_estimator("mocap", params())
    ep, ev, ea = [], [], []
    rng = __import__("random").Random(4)
    for truth, imu, _ in stream(circle(2.0, 1.0), 12.0, seed=3):
        est.on_imu(imu)
        if truth.time_usec % 10_000 == 0:  # 100 Hz mocap, 2 mm noise
            pos = tuple(p + rng.gauss(0.0, 0.002) for p in truth.position_ned_m)
            est.on_odometry(
                OdometryMeasurement(truth.time_usec, pos, truth.q_ned_frd, (0, 0, 0), (0, 0, 0))
            )
        if truth.time_usec > 3e6:
            s = est.state()
            ep.append(math.dist(s.position_m, ned_to_enu(truth.position_ned_m)))
            ev.append(math.dist(s.velocity_mps, ned_to_enu(truth.velocity_ned_mps)))
            ea.append(angle_between(est.att.q, truth.q_ned_frd))
    assert max(ep) < 0.02
    assert rms(ev) < 0.08
    assert max(ea) < math.radians(0.5)
    assert est.health().valid
    for _truth, imu, _ in stream(circle(2.0, 1.0), 0.5, seed=5):  # IMU only: mocap lost
        est.on_imu(dataclasses.replace(imu, time_usec=imu.time_usec + 12_000_000))
    assert "no ODOMETRY" in est.health().reason


def test_synthetic_generator_is_physical():
    """The generator's attitude makes the specific force the thrust axis: f = (0, 0, -|f|)."""
    acc = (1.5, -0.7, 0.4)
    rows = attitude_from_accel(acc, 0.8)
    fw = (acc[0], acc[1], acc[2] - 9.80665)
    f = [sum(rows[k][a] * fw[k] for k in range(3)) for a in range(3)]
    assert f[0] == pytest.approx(0.0, abs=1e-12) and f[1] == pytest.approx(0.0, abs=1e-12)
    q = quat_from_rotmat(rows)
    back = quat_to_rotmat(q)
    for i in range(3):
        assert back[i] == pytest.approx(rows[i], abs=1e-12)
    # the nose (body x) points along the commanded heading in the horizontal plane
    assert math.atan2(rows[1][0], rows[0][0]) == pytest.approx(0.8, abs=0.02)
    _truth, imu, gps = next(iter(stream(hover(), 0.01, SensorNoise.ideal())))
    assert imu.accel_frd_mps2 == pytest.approx((0.0, 0.0, -9.80665))
    assert gps is not None and isinstance(imu, ImuMeasurement)


def test_docs_parameter_table_is_the_generated_one():
    from autopilot.estimation.params import markdown_table

    docs = Path(__file__).resolve().parents[2] / "docs" / "estimation.md"
    assert markdown_table() in docs.read_text()
