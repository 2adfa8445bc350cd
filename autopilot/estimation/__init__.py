"""State estimation: measurements in (MAVLink frames), `VehicleState` out (internal frame).

`make_estimator(name, params)` builds one of: "ekf" (sensors: IMU, magnetometer, barometer,
GPS), "mocap" (ODOMETRY + IMU), "truth" (HIL_STATE_QUATERNION). See docs/estimation.md.
"""

from __future__ import annotations

from pathlib import Path

from autopilot.estimation.base import Estimator, EstimatorHealth
from autopilot.estimation.measurements import (
    GpsMeasurement,
    ImuMeasurement,
    OdometryMeasurement,
    StateQuaternionMeasurement,
)
from autopilot.estimation.params import EstimatorParams, load_params

ESTIMATORS = ("ekf", "mocap", "truth")


def make_estimator(
    name: str | None = None, params: EstimatorParams | str | Path | None = None
) -> Estimator:
    """Estimator by name ("ekf" | "mocap" | "truth"); None -> `params.name`. `params` is an
    `EstimatorParams`, the path of an estimator TOML file, or None for the defaults."""
    p = params if isinstance(params, EstimatorParams) else load_params(params)
    name = name or p.name
    if name == "ekf":
        from autopilot.estimation.ins import InsEstimator

        return InsEstimator(p)
    if name == "mocap":
        from autopilot.estimation.mocap import MocapEstimator

        return MocapEstimator(p)
    if name == "truth":
        from autopilot.estimation.truth import TruthEstimator

        return TruthEstimator(p)
    raise ValueError(f"unknown estimator {name!r} (known: {', '.join(ESTIMATORS)})")


__all__ = [
    "ESTIMATORS",
    "Estimator",
    "EstimatorHealth",
    "EstimatorParams",
    "GpsMeasurement",
    "ImuMeasurement",
    "OdometryMeasurement",
    "StateQuaternionMeasurement",
    "load_params",
    "make_estimator",
]
