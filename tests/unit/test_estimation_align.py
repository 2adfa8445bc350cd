"""ekf.initial_attitude = "truth": an experiment starting in free fall still aligns at once."""

from __future__ import annotations

import math
from dataclasses import replace

from autopilot.estimation import make_estimator
from autopilot.estimation.measurements import ImuMeasurement, StateQuaternionMeasurement
from autopilot.estimation.params import EstimatorParams
from quadsil import frames, wire

FLAGS = wire.HIL_SENSOR_ACCEL | wire.HIL_SENSOR_GYRO | wire.HIL_SENSOR_MAG


def _free_fall_imu(t_usec: int, flags: int = FLAGS) -> ImuMeasurement:
    # Free fall: the accelerometer reads zero specific force, no gravity to align on.
    return ImuMeasurement(t_usec, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.21, 0.015, 0.43),
                          1013.25, 0.0, 15.0, flags)  # fmt: skip


def _truth(t_usec: int, eta: tuple[float, float, float]) -> StateQuaternionMeasurement:
    q = frames.quat_ned_frd_from_internal(eta)
    return StateQuaternionMeasurement(t_usec, q, (0, 0, 0), 47.4, 8.5, 488.0, (0, 0, 0), (0, 0, 0))


def test_sensors_alignment_waits_in_free_fall() -> None:
    est = make_estimator("ekf")
    for k in range(50):
        est.on_state_quaternion(_truth(k * 2000, (0.0, 0.0, 1.0)))
        est.on_imu(_free_fall_imu(k * 2000, FLAGS | (wire.HIL_SENSOR_RESET if k == 0 else 0)))
    assert not est.aligned  # type: ignore[attr-defined]


def test_truth_alignment_takes_the_first_attitude_and_is_not_reset_by_the_reset_bit() -> None:
    p = EstimatorParams()
    p = replace(p, ekf=replace(p.ekf, initial_attitude="truth"))
    est = make_estimator("ekf", p)
    eta = (0.1, -0.2, 1.0)
    est.on_state_quaternion(_truth(0, eta))
    est.on_imu(_free_fall_imu(0, FLAGS | wire.HIL_SENSOR_RESET))  # the plant's first sample
    for k in range(1, 20):  # no magnetometer after the first: nothing pulls the heading
        est.on_imu(_free_fall_imu(k * 2000, wire.HIL_SENSOR_ACCEL | wire.HIL_SENSOR_GYRO))
    got = est.state().euler_rad
    assert all(math.isclose(a, b, abs_tol=1e-3) for a, b in zip(got, eta, strict=True)), got
    assert est.health().counters["time_jumps"] == 0


def _manoeuvre_imu(t_usec: int) -> ImuMeasurement:
    # Level, but accelerating at 1.5 g up: |f| - g = 4.9 m/s^2, and a 2 m/s^2 push forward.
    return ImuMeasurement(t_usec, (2.0, 0.0, -14.7), (0.0, 0.0, 0.0), (0.21, 0.015, 0.43),
                          1013.25, 0.0, 15.0, FLAGS)  # fmt: skip


def test_a_known_initial_attitude_gets_no_fast_alignment() -> None:
    """Given by the truth, the first attitude is not coarse: the normal gains from the start. With
    the 8x alignment gains the paper's start (free fall, then a manoeuvre at >= 1 g) pulled it
    6 deg off in 1 s; here 1 s of a level manoeuvre whose specific force tilts 8 deg forward
    (the gravity gate is out: |f| - g > 1 m/s^2) must leave the known attitude alone."""
    p = EstimatorParams()
    p = replace(p, ekf=replace(p.ekf, initial_attitude="truth", accel_gravity_gate_mps2=10.0))
    est = make_estimator("ekf", p)
    est.on_state_quaternion(_truth(0, (0.0, 0.0, 0.0)))
    for k in range(501):
        est.on_imu(_manoeuvre_imu(k * 2000))
    # normal gain 0.6 rad/s for 1 s toward the 7.8 deg: ~3.5 deg (1 - e^-0.6 of it), 8x: all
    pitch_deg = math.degrees(est.state().euler_rad[1])
    assert abs(pitch_deg) < 4.5, pitch_deg
    assert est.att.gain_factor == 1.0  # type: ignore[attr-defined]


def test_initial_position_truth_starts_on_the_truth_not_the_first_fix() -> None:
    """ekf.initial_position = "truth": the first HIL_STATE_QUATERNION's position/velocity, not
    the first GPS fix (here 1 m east of it); "gps" (the default) starts on the fix."""
    from autopilot.estimation.measurements import GpsMeasurement
    from autopilot.estimation.params import OriginParams

    origin = OriginParams("configured", 47.4, 8.5, 488.0)
    geo = frames.GeoOrigin(47.4, 8.5, 488.0)
    lat, lon, alt = geo.ned_to_geodetic(0.0, 1.0, 0.0)
    for mode, east_m in (("truth", 0.0), ("gps", 1.0)):
        p = EstimatorParams(origin=origin)
        p = replace(p, ekf=replace(p.ekf, initial_attitude="truth", initial_position=mode))
        est = make_estimator("ekf", p)
        est.on_state_quaternion(_truth(0, (0.0, 0.0, 0.0)))  # at the origin, at rest
        est.on_imu(_free_fall_imu(0))
        est.on_gps(GpsMeasurement(0, lat, lon, alt, (0.0, 0.0, 0.0), 0.3, 0.5, 3, 10))
        x_east = est.state().position_m[0]  # internal frame: x east
        assert math.isclose(x_east, east_m, abs_tol=1e-3), (mode, x_east)
        assert est.consumes == frozenset({115})  # type: ignore[attr-defined]
