"""The "mocap" estimator: ODOMETRY (motion capture: position, attitude) fused with the IMU.

Attitude: the gyro integrated by `AttitudeFilter`, pulled toward the ODOMETRY attitude (all
three axes); rates are the bias-corrected gyro. Position/velocity: `AxisKF` on the three axes
(one shared covariance), accelerometer as prediction input, ODOMETRY position as measurement,
so velocity comes from the IMU and the mocap together rather than from differencing.
ODOMETRY positions are already local NED; the geodetic origin (for reporting only) is the
configured one or the first GPS fix.
"""

from __future__ import annotations

import math

from autopilot.estimation.attitude import AttitudeFilter
from autopilot.estimation.base import EstimatorHealth, gps_fix_usable, vehicle_state_from_ned
from autopilot.estimation.health import Gate, age_s, test_ratio
from autopilot.estimation.kf import AxisKF
from autopilot.estimation.measurements import (
    GpsMeasurement,
    ImuMeasurement,
    OdometryMeasurement,
    StateQuaternionMeasurement,
)
from autopilot.estimation.output import GyroLowPass, OutputPredictor
from autopilot.estimation.params import EstimatorParams
from autopilot.types import VehicleState
from quadsil.frames import GeoOrigin, quat_to_rotmat
from quadsil.mav import G0_MPS2
from quadsil.wire import HIL_SENSOR_ACCEL, HIL_SENSOR_GYRO

G_MPS2 = G0_MPS2
H_POS = (1.0, 0.0, 0.0, 0.0)
IMU_BITS = HIL_SENSOR_ACCEL | HIL_SENSOR_GYRO


def attitude_error_world(q_meas, q_est) -> tuple[float, float, float]:
    """Rotation vector eps (world, rad) with R_meas ~= Exp(eps) R_est: 2 vec(q_meas q_est^-1)."""
    aw, ax, ay, az = q_meas
    bw, bx, by, bz = q_est[0], -q_est[1], -q_est[2], -q_est[3]
    w = aw * bw - ax * bx - ay * by - az * bz
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    s = 2.0 if w >= 0.0 else -2.0  # shortest way round
    return (s * x, s * y, s * z)


class MocapEstimator:
    name = "mocap"
    consumes = frozenset({331})  # ODOMETRY, beyond HIL_SENSOR/HIL_GPS

    def __init__(self, params: EstimatorParams | None = None):
        self.params = params or EstimatorParams()
        self.reset()

    def reset(self) -> None:
        p = self.params.mocap
        self._origin: GeoOrigin | None = self.params.origin.configured()
        self.att = AttitudeFilter(p.att_kp, p.att_ki, p.att_kp, p.gyro_bias_max_radps)
        self.kf = AxisKF(3, p.accel_noise_mps2_rthz, p.accel_bias_noise_mps3_rthz, 0.0)
        self.ready = False
        self.last_imu_usec = -1
        self.last_odom_usec = -1
        self.last_time_usec = 0
        self.body_rate_frd: tuple[float, ...] = (0.0, 0.0, 0.0)
        op = self.params.output
        self.out = OutputPredictor(p.output_tau_s, p.output_tau_s)
        self.gyro_lp = GyroLowPass(op.gyro_cutoff_hz, 500.0)
        self.gate = Gate(p.pos_gate_sigma)
        self.counters = {"imu": 0, "odometry": 0, "rejected_nonfinite": 0, "resets": 0}
        self._cache: VehicleState | None = None

    @property
    def origin(self) -> GeoOrigin | None:
        return self._origin

    def on_imu(self, m: ImuMeasurement) -> None:
        if m.fields_updated & IMU_BITS != IMU_BITS:
            return
        f, w = m.accel_frd_mps2, m.gyro_frd_radps
        if not math.isfinite(f[0] + f[1] + f[2] + w[0] + w[1] + w[2]):
            self.counters["rejected_nonfinite"] += 1
            return
        t = m.time_usec
        self.counters["imu"] += 1
        self.last_time_usec = max(self.last_time_usec, t)
        if not self.ready or self.last_imu_usec < 0 or t <= self.last_imu_usec:
            self.last_imu_usec = t
            return
        dt = min((t - self.last_imu_usec) * 1e-6, 0.02)
        self.last_imu_usec = t
        self.body_rate_frd = self.gyro_lp.apply(self.att.propagate(w, dt), dt)
        r = self.att.r
        fx, fy, fz = f
        a = (
            r[0] * fx + r[1] * fy + r[2] * fz,
            r[3] * fx + r[4] * fy + r[5] * fz,
            r[6] * fx + r[7] * fy + r[8] * fz + G_MPS2,
        )
        kf = self.kf
        kf.predict(a, dt)
        # the output predictor integrates the same input (bias removed) and follows the KF
        b = kf.b
        self.out.step((a[0] - b[0], a[1] - b[1], a[2] - b[2]), kf.p, kf.v, dt)
        self._cache = None

    def on_odometry(self, m: OdometryMeasurement) -> None:
        vals = (*m.position_ned_m, *m.q_ned_frd)
        if not math.isfinite(math.fsum(vals)) or sum(c * c for c in m.q_ned_frd) < 0.5:
            self.counters["rejected_nonfinite"] += 1
            return
        t = m.time_usec
        self.counters["odometry"] += 1
        self.last_odom_usec = t
        self.last_time_usec = max(self.last_time_usec, t)
        r_var = self.params.mocap.pos_noise_m**2
        pos = list(m.position_ned_m)
        if not self.ready:
            self.att.reset(m.q_ned_frd)
            vel = m.velocity_frd_mps
            rows = quat_to_rotmat(m.q_ned_frd)
            v_ned = [sum(rows[i][k] * vel[k] for k in range(3)) for i in range(3)]
            if not math.isfinite(sum(v_ned)):
                v_ned = [0.0, 0.0, 0.0]
            self.kf.init(pos, v_ned, r_var, 0.25, 0.1, 0.0)
            self.ready = True
            self._cache = None
            return
        ex, ey, ez = attitude_error_world(m.q_ned_frd, self.att.q)
        self.att.eps_tilt = (ex, ey, 0.0)
        self.att.eps_heading = ez
        kf = self.kf
        ys = [pos[i] - kf.p[i] for i in range(3)]
        s = kf.innovation_variance(H_POS, r_var)
        ratio = max(test_ratio(y, s, self.gate.sigma) for y in ys)
        if self.gate.check(ratio, t):
            kf.update(H_POS, ys, r_var)
            kf.clamp_bias(2.0)
        elif self.gate.failing_for_s(t) > self.params.health.gate_fail_s:
            self.counters["resets"] += 1
            p0 = list(kf.p)
            kf.init(pos, list(kf.v), r_var, kf.p11, kf.p22, 0.0)
            self.out.shift([pos[i] - p0[i] for i in range(3)], (0.0, 0.0, 0.0))
            self.gate.clear()
        self._cache = None

    def on_gps(self, m: GpsMeasurement) -> None:
        if self._origin is None and gps_fix_usable(m):
            self._origin = GeoOrigin(m.lat_deg, m.lon_deg, m.alt_m)

    def on_state_quaternion(self, m: StateQuaternionMeasurement) -> None:
        return None

    def state(self) -> VehicleState:
        if self._cache is None:
            kf, o = self.kf, self.out
            use = self.params.output.predictor and o.ready
            self._cache = vehicle_state_from_ned(
                tuple(o.p if use else kf.p),
                tuple(o.v if use else kf.v),
                self.att.q,
                self.body_rate_frd,
            )
        return self._cache

    def health(self, now_usec: int | None = None) -> EstimatorHealth:
        hp = self.params.health
        now = max(self.last_time_usec, now_usec or 0)
        reason = ""
        if not self.ready:
            reason = "waiting for ODOMETRY"
        elif age_s(now, self.last_imu_usec) > hp.imu_timeout_s:
            reason = f"no IMU for {age_s(now, self.last_imu_usec):.3f} s"
        elif age_s(now, self.last_odom_usec) > hp.odometry_timeout_s:
            reason = f"no ODOMETRY for {age_s(now, self.last_odom_usec):.3f} s"
        elif not self.kf.healthy():
            reason = "estimate not finite"
        elif self.gate.failing_for_s(now) > hp.gate_fail_s:
            reason = f"mocap innovations beyond gate for {self.gate.failing_for_s(now):.2f} s"
        counters = dict(self.counters, rejected_gate=self.gate.rejected)
        return EstimatorHealth(
            valid=not reason,
            reason=reason,
            position_std_m=math.sqrt(max(self.kf.p00, 0.0)),
            velocity_std_mps=math.sqrt(max(self.kf.p11, 0.0)),
            attitude_std_rad=math.nan,
            test_ratios={"mocap_pos": self.gate.test_ratio},
            counters=counters,
            time_usec=now,
        )
