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
