"""The "truth" estimator: HIL_STATE_QUATERNION as is, for controller experiments.

Position comes from lat/lon/alt through the local origin (`quadsil.frames.GeoOrigin`), so it
carries the wire's quantisation: lat/lon in degE7 (1e-7 deg = 1.1 cm north, 0.75 cm east at
47 deg), alt in mm, velocity in cm/s, acceleration in mG. Attitude and rates are floats.
"""

from __future__ import annotations

import math

from autopilot.estimation.base import EstimatorHealth, vehicle_state_from_ned
from autopilot.estimation.health import age_s
from autopilot.estimation.measurements import (
    GpsMeasurement,
    ImuMeasurement,
    OdometryMeasurement,
    StateQuaternionMeasurement,
)
from autopilot.estimation.params import EstimatorParams
from autopilot.types import VehicleState
from quadsil.frames import GeoOrigin

# 1-sigma of a uniform quantisation step: step / sqrt(12)
POS_QUANT_STD_M = 0.0111 / math.sqrt(12.0)
VEL_QUANT_STD_MPS = 0.01 / math.sqrt(12.0)


class TruthEstimator:
    name = "truth"
    consumes = frozenset({115})  # HIL_STATE_QUATERNION, beyond HIL_SENSOR/HIL_GPS

    def __init__(self, params: EstimatorParams | None = None):
        self.params = params or EstimatorParams()
        self.reset()

    def reset(self) -> None:
        self._origin: GeoOrigin | None = self.params.origin.configured()
        self._state = VehicleState()
        self.last_usec = -1
        self.last_time_usec = 0
        self.counters = {"state_quaternion": 0, "rejected_nonfinite": 0, "time_jumps": 0}

    @property
    def origin(self) -> GeoOrigin | None:
        return self._origin

    def on_state_quaternion(self, m: StateQuaternionMeasurement) -> None:
        vals = (*m.q_ned_frd, *m.body_rate_frd_radps, m.lat_deg, m.lon_deg, m.alt_m, *m.vel_ned_mps)
        if not math.isfinite(math.fsum(vals)) or sum(c * c for c in m.q_ned_frd) < 0.5:
            self.counters["rejected_nonfinite"] += 1
            return
        if self.last_usec >= 0 and m.time_usec < self.last_usec:
            self.counters["time_jumps"] += 1
        if self._origin is None:
            self._origin = GeoOrigin(m.lat_deg, m.lon_deg, m.alt_m)
        pos = self._origin.geodetic_to_ned(m.lat_deg, m.lon_deg, m.alt_m)
        self._state = vehicle_state_from_ned(pos, m.vel_ned_mps, m.q_ned_frd, m.body_rate_frd_radps)
        self.last_usec = m.time_usec
        self.last_time_usec = max(self.last_time_usec, m.time_usec)
        self.counters["state_quaternion"] += 1

    def on_imu(self, m: ImuMeasurement) -> None:
        self.last_time_usec = max(self.last_time_usec, m.time_usec)

    def on_gps(self, m: GpsMeasurement) -> None:
        return None

    def on_odometry(self, m: OdometryMeasurement) -> None:
        return None

    def state(self) -> VehicleState:
        return self._state

    def health(self, now_usec: int | None = None) -> EstimatorHealth:
        now = max(self.last_time_usec, now_usec or 0)
        age = age_s(now, self.last_usec)
        reason = ""
        if self.last_usec < 0:
            reason = "waiting for HIL_STATE_QUATERNION"
        elif age > self.params.health.truth_timeout_s:
            reason = f"no HIL_STATE_QUATERNION for {age:.3f} s"
        return EstimatorHealth(
            valid=not reason,
            reason=reason,
            position_std_m=POS_QUANT_STD_M,
            velocity_std_mps=VEL_QUANT_STD_MPS,
            attitude_std_rad=0.0,
            counters=dict(self.counters),
            time_usec=now,
        )
