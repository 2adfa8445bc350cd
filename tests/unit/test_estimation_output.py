"""What the controller is fed (autopilot/estimation/output.py): the output predictor and the
gyro low-pass.

The bound on a fusion step: both the filter and the output integrate the same IMU input, so
in the IMU sample after a fix the output's velocity moves by the input (|a| dt, ~0.2 mm/s at
hover with the synthetic 0.05 m/s^2 accelerometer noise at 500 Hz) plus the spread correction,
|e_v| dt / tau_vel (1.1 x with EKF2's small integral term): with e_v of the filter's
~1 cm/s steps, 0.1 mm/s at tau 0.25 s. Bound: 1 mm/s, while the filter itself steps by several
mm/s at the same fixes (checked, so the test can fail).
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from autopilot.estimation import EstimatorParams, make_estimator
from autopilot.estimation.output import GyroLowPass, OutputPredictor
from autopilot.estimation.params import OriginParams, OutputParams
from autopilot.estimation.synthetic import hover, stream
from quadsil.frames import GeoOrigin, ned_to_enu

HOME = GeoOrigin()
STEP_BOUND_MPS = 1e-3  # the controller's velocity change in the IMU sample after a fix


def params(**output) -> EstimatorParams:
    return EstimatorParams(origin=OriginParams(mode="configured"), output=OutputParams(**output))


def fix_steps(est, duration_s: float = 12.0, settle_s: float = 4.0, hook=None):
    """Per GPS fix after settle_s: (the filter's velocity step at the fix, the controller's
    velocity change from before the fix to after the next IMU sample), m/s."""
    kf_steps, ctrl_steps = [], []
    pending = None
    for truth, imu, gps in stream(hover(), duration_s, None, 3, HOME):
        if hook is not None:
            gps = hook(truth, gps)
        if pending is not None:  # GPS comes with the IMU sample of its step: before it here
            est.on_imu(imu)
            ctrl_steps.append(math.dist(est.state().velocity_mps, pending))
            pending = None
        else:
            est.on_imu(imu)
        if gps is not None and truth.time_usec >= settle_s * 1e6:
            v_ctrl = est.state().velocity_mps
            v_kf = est.kf_velocity_ned()
            est.on_gps(gps)
            kf_steps.append(math.dist(est.kf_velocity_ned(), v_kf))
            pending = v_ctrl
        elif gps is not None:
            est.on_gps(gps)
    return kf_steps, ctrl_steps


def test_gps_fusion_does_not_step_the_controllers_velocity():
    est = make_estimator("ekf", params())
    kf, ctrl = fix_steps(est)
    assert max(kf) > 3 * STEP_BOUND_MPS  # the filter does step at its fixes
    assert max(ctrl) < STEP_BOUND_MPS, f"{max(ctrl) * 1e3:.2f} mm/s"
    # and the same filter without the output predictor hands its steps on
    est_raw = make_estimator("ekf", params(predictor=False))
    _, ctrl_raw = fix_steps(est_raw)
    assert max(ctrl_raw) > 3 * STEP_BOUND_MPS


def test_output_tracks_the_filter_and_truth():
    """After settling the output stays within the filter's own scatter of it (synthetic GPS
    0.3 m / 0.05 m/s: fix-to-fix corrections up to ~0.1 m/s spread over tau_vel) and is no
    further from the truth than the filter (docs/estimation.md's accuracy)."""
    est = make_estimator("ekf", params())
    d_p, d_v, e_out, e_kf = [], [], [], []
    for truth, imu, gps in stream(hover(), 15.0, None, 4, HOME):
        est.on_imu(imu)
        if gps is not None:
            est.on_gps(gps)
        if truth.time_usec < 8e6:
            continue
        p_kf, v_kf = est.kf_position_ned(), est.kf_velocity_ned()
        ep, ev = est.out.tracking_error(p_kf, v_kf)
        d_p.append(ep)
        d_v.append(ev)
        true_enu = ned_to_enu(truth.position_ned_m)
        e_out.append(math.dist(est.state().position_m, true_enu))
        e_kf.append(math.dist(ned_to_enu(p_kf), true_enu))
    assert max(d_p) < 0.1 and max(d_v) < 0.15
    rms = lambda x: math.sqrt(sum(v * v for v in x) / len(x))  # noqa: E731
    assert rms(e_out) < rms(e_kf) + 0.01


def test_gps_jump_of_5_m_is_rejected_then_reset_as_a_jump():
    """A 5 m GPS jump: rejected by the gate (the controller's position does not move toward
    it), then after gate_fail_s reset to GPS: the output jumps with the filter (a reset is not a
    correction to spread) and health is invalid for invalid_hold_s (the autopilot lands)."""
    est = make_estimator("ekf", params())
    t_jump = 8_000_000
    log = []

    def hook(truth, gps):
        if gps is not None and truth.time_usec >= t_jump:
            n, e, d = HOME.geodetic_to_ned(gps.lat_deg, gps.lon_deg, gps.alt_m)
            lat, lon, _ = HOME.ned_to_geodetic(n + 5.0, e, d)
            gps = dataclasses.replace(gps, lat_deg=lat, lon_deg=lon)
        if gps is not None:
            log.append((truth.time_usec, est.state().position_m[1], est.health()))
        return gps

    fix_steps(est, duration_s=12.0, hook=hook)
    before = [y for t, y, _ in log if t < t_jump]
    rejected = [y for t, y, _ in log if t_jump + 100_000 <= t < t_jump + 900_000]
    after = [(y, h) for t, y, h in log if t > t_jump + 1_300_000]
    y0 = before[-1]
    assert rejected and max(abs(y - y0) for y in rejected) < 0.2  # north (ENU y) ignores it
    h = est.health()
    assert h.counters["rejected_gps_pos"] >= 5 and h.counters["resets"] >= 1
    assert after and abs(after[-1][0] - (y0 + 5.0)) < 0.5  # follows GPS after the reset
    assert any(not hh.valid and "GPS" in hh.reason for _, hh in after)


def test_output_predictor_spreads_a_step_over_tau():
    """A filter step of 1 cm/s reaches the output as a ramp: after one 2 ms sample 0.08 mm/s
    (dt / tau), after tau about 63 % (first order; the small integral adds ~10 %)."""
    op = OutputPredictor(0.25, 0.25)
    op.reset((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    dt, v_kf, p_kf = 0.002, [0.01, 0.0, 0.0], [0.0, 0.0, 0.0]
    op.step((0.0, 0.0, 0.0), p_kf, v_kf, dt)
    assert op.v[0] == pytest.approx(0.01 * dt / 0.25 * 1.0 + 0.1 * 0.01 * dt * dt / 0.25**2)
    for _ in range(round(0.25 / dt) - 1):
        p_kf[0] += v_kf[0] * dt
        op.step((0.0, 0.0, 0.0), p_kf, v_kf, dt)
    assert 0.6 * 0.01 < op.v[0] < 0.8 * 0.01


def test_gyro_lowpass_butterworth_response():
    """DC gain 1, -3 dB at the cut-off, at least -23 dB two octaves above (2nd order), primed
    at rest; cut-off 0 passes the sample through; the coefficients follow a changed IMU rate."""

    def gain(f_hz: float, fs: float = 500.0, fc: float = 40.0) -> float:
        lp = GyroLowPass(fc, fs)
        n = int(fs * 2)
        out = [lp.apply((math.sin(2 * math.pi * f_hz * k / fs), 0.0, 0.0), 1 / fs)[0]
               for k in range(n)]  # fmt: skip
        return max(abs(x) for x in out[n // 2 :])

    assert GyroLowPass(40.0, 500.0).apply((0.3, -0.2, 0.1), 0.002) == pytest.approx(
        (0.3, -0.2, 0.1)
    )
    assert gain(2.0) == pytest.approx(1.0, abs=0.01)
    assert gain(40.0) == pytest.approx(1 / math.sqrt(2), abs=0.03)
    assert gain(160.0) < 0.07  # bilinear: a little more than -24 dB so close to Nyquist
    assert GyroLowPass(0.0, 500.0).apply((1.0, 2.0, 3.0), 0.002) == (1.0, 2.0, 3.0)
    lp = GyroLowPass(40.0, 500.0)
    lp.apply((0.0, 0.0, 0.0), 0.001)
    assert lp.sample_hz == pytest.approx(1000.0)
