"""The sensor-based estimator ("ekf"): a loosely coupled INS in plain floats.

- Attitude: `AttitudeFilter` (Mahony-type) on gyro, with the tilt corrected from the
  accelerometer and the heading from the magnetometer. A multirotor's accelerometer sees the
  thrust, not gravity, whenever it accelerates, so while GPS is fresh the tilt reference is the
  GPS velocity change over a window (the specific-force integral must equal dv - g dt, as in
  ArduPilot's DCM); without GPS it falls back to gravity, gated on | |f| - g |.
- Position/velocity: `AxisKF`, the accelerometer rotated to NED as the prediction input, with a
  world-frame accelerometer bias per axis; GPS position and velocity and the barometer (with its
  own offset state) as measurements. GPS delay: a short history of estimates; the innovation is
  taken against the estimate at the measurement time and the correction applied to the present
  and to the history since then.
Internally MAVLink frames (NED/FRD); `state()` converts through `quadsil.frames`.
What the controller sees is the output predictor's state (`output.py`), not the filter's.
Over 400 lines: the IMU path, the three fusions and the health report share one filter's state
(the math is in attitude.py, kf.py, output.py).
"""

from __future__ import annotations

import math
from collections import deque

from autopilot.estimation.attitude import AttitudeFilter, align
from autopilot.estimation.base import (
    EstimatorHealth,
    gps_fix_usable,
    vehicle_state_from_ned,
)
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
from quadsil.atmosphere import alt_m_from_pressure_hpa
from quadsil.frames import GeoOrigin
from quadsil.mav import G0_MPS2
from quadsil.wire import HIL_SENSOR_ACCEL, HIL_SENSOR_BARO, HIL_SENSOR_GYRO, HIL_SENSOR_MAG

G_MPS2 = G0_MPS2
H_POS = (1.0, 0.0, 0.0, 0.0)
H_VEL = (0.0, 1.0, 0.0, 0.0)
H_BARO = (1.0, 0.0, 0.0, 1.0)  # baro down-position = p_down + offset
HISTORY_S = 0.6  # estimates kept for delay compensation: gps_delay_s <= 0.5
TILT_LP_TAU_S = 2.0  # low-pass of the tilt disagreement reported as attitude_std_rad
ALIGN_ACCEL_TOL_MPS2 = 2.5  # | |f| - g | allowed at alignment
TRUTH_INIT_STD_M = 0.01  # 1-sigma of a position/velocity taken from HIL_STATE_QUATERNION


class InsEstimator:
    name = "ekf"

    @property
    def consumes(self) -> frozenset[int]:
        """Plant messages used beyond HIL_SENSOR/HIL_GPS: HIL_STATE_QUATERNION (115) only to
        start on, when ekf.initial_attitude or ekf.initial_position is "truth"."""
        p = self.params.ekf
        uses_truth = "truth" in (p.initial_attitude, p.initial_position)
        return frozenset({115}) if uses_truth else frozenset()

    def __init__(self, params: EstimatorParams | None = None):
        self.params = params or EstimatorParams()
        self.reset()

    # ------------------------------------------------------------------ lifecycle
    def reset(self) -> None:
        p, hp = self.params.ekf, self.params.health
        self._origin: GeoOrigin | None = self.params.origin.configured()
        self.att = AttitudeFilter(p.att_kp, p.att_ki, p.mag_kp, p.gyro_bias_max_radps)
        self.kf_ne = AxisKF(2, p.accel_noise_mps2_rthz, p.accel_bias_noise_mps3_rthz, 0.0)
        self.kf_d = AxisKF(1, p.accel_noise_mps2_rthz, p.accel_bias_noise_mps3_rthz, 0.0)
        self.kf_d.q_c = p.baro_offset_noise_m_rts**2
        self._q_v0 = p.accel_noise_mps2_rthz**2
        self._q_gain = p.accel_noise_per_accel_rthz**2
        self.decl_rad = math.radians(p.mag_declination_deg)
        self.aligned = False
        self._truth_q: tuple[float, float, float, float] | None = None
        self._truth_pv: StateQuaternionMeasurement | None = None  # ekf.initial_position = truth
        self.pos_ready = False
        self.baro_ready = False
        self.align_usec = -1
        self.last_imu_usec = -1
        self.last_gps_usec = -1
        self.last_time_usec = 0
        self.gps_tilt_until_usec = -1
        self.last_gps_tilt_usec = -1
        self.body_rate_frd: tuple[float, ...] = (0.0, 0.0, 0.0)
        op = self.params.output
        self.out = OutputPredictor(op.tau_vel_s, op.tau_pos_s)
        self.gyro_lp = GyroLowPass(op.gyro_cutoff_hz, 500.0)
        self.cum_rf = [0.0, 0.0, 0.0]  # integral of R f dt, world NED, m/s
        n_hist = int(HISTORY_S * 1000) + 8  # up to 1 kHz IMU
        self.history: deque[list[float]] = deque(maxlen=n_hist)
        self.gps_hist: deque[tuple[int, tuple[float, ...], tuple[float, ...]]] = deque(maxlen=64)
        self.baro_sum = 0.0
        self.baro_n = 0
        self.last_baro_fusion_usec = -1
        self.tilt_err_ms = 0.0  # low-passed squared tilt disagreement, rad^2
        self.gates = {
            "gps_pos": Gate(p.gps_pos_gate_sigma),
            "gps_alt": Gate(p.gps_pos_gate_sigma),
            "gps_vel": Gate(p.gps_vel_gate_sigma),
            "baro": Gate(p.baro_gate_sigma),
        }
        self.counters = {
            "imu": 0,
            "gps": 0,
            "baro_fusions": 0,
            "rejected_nonfinite": 0,
            "rejected_no_fix": 0,
            "imu_gaps": 0,
            "time_jumps": 0,
            "resets": 0,
        }
        self.latched_reason = ""
        self.latched_until_usec = -1
        self._state_cache: VehicleState | None = None
        self._hp = hp

    @property
    def origin(self) -> GeoOrigin | None:
        return self._origin

    def reset_attitude(self, q_ned_frd: tuple[float, float, float, float]) -> None:
        """Force the attitude estimate (tests: convergence from a wrong attitude)."""
        self.att.reset(q_ned_frd, keep_bias=True)
        self.aligned = True
        self._state_cache = None

    def _latch(self, reason: str, t_usec: int) -> None:
        self.latched_reason = reason
        self.latched_until_usec = t_usec + int(self._hp.invalid_hold_s * 1e6)

    # ------------------------------------------------------------------ IMU (500 Hz hot path)
    def on_imu(self, m: ImuMeasurement) -> None:
        t = m.time_usec
        flags = m.fields_updated
        if self.last_imu_usec >= 0 and (t < self.last_imu_usec or flags & (1 << 31)):
            self.counters["time_jumps"] += 1
            counters = self.counters
            self.reset()
            self.counters = counters
            self._latch("sensor time jumped back or stream reset: re-initialised", t)
        f = m.accel_frd_mps2
        w = m.gyro_frd_radps
        if flags & HIL_SENSOR_ACCEL != HIL_SENSOR_ACCEL or flags & HIL_SENSOR_GYRO != (
            HIL_SENSOR_GYRO
        ):
            return  # no fresh inertial data: nothing to propagate with
        fx, fy, fz = f
        wx, wy, wz = w
        if not math.isfinite(fx + fy + fz + wx + wy + wz):
            self.counters["rejected_nonfinite"] += 1
            return
        self.counters["imu"] += 1
        self.last_time_usec = max(self.last_time_usec, t)
        mag = m.mag_frd_gauss
        mag_ok = flags & HIL_SENSOR_MAG == HIL_SENSOR_MAG and math.isfinite(sum(mag))
        if flags & HIL_SENSOR_MAG and not mag_ok:
            self.counters["rejected_nonfinite"] += 1
        if not self.aligned and self._truth_q is not None:
            self.att.reset(self._truth_q)  # the experiment's known initial attitude
            self.aligned = True
            # known, not coarse: no fast alignment. With 8x gains the gravity reference of the
            # paper's start (free fall, then 1 g of manoeuvre) pulled it 6 deg off in 1 s, the
            # KF learnt the 0.4 m/s^2 of tilt leak as an accelerometer bias and kept it ~15 s
            self.align_usec = t - int(self.params.ekf.align_time_s * 1e6) - 1
            self.last_imu_usec = t
            return
        if not self.aligned:
            fn = math.sqrt(fx * fx + fy * fy + fz * fz)
            # in free fall (or a bad sample) the accelerometer says nothing about the tilt
            if mag_ok and abs(fn - G_MPS2) < ALIGN_ACCEL_TOL_MPS2:
                self.att.reset(align(f, mag, self.decl_rad))
                self.aligned = True
                self.align_usec = t
                self.last_imu_usec = t
            return
        dt = (t - self.last_imu_usec) * 1e-6
        self.last_imu_usec = t
        if dt <= 0.0:
            return
        if dt > self._hp.imu_timeout_s:
            self.counters["imu_gaps"] += 1
            self._latch(f"IMU gap of {dt:.3f} s", t)
            dt = min(dt, 0.02)  # integrate no further than a plausible step

        att = self.att
        att.gain_factor = (
            self.params.ekf.align_gain_factor
            if t - self.align_usec < self.params.ekf.align_time_s * 1e6
            else 1.0
        )
        r = att.r
        if mag_ok:
            att.set_heading_error(mag, self.decl_rad)
        if t > self.gps_tilt_until_usec:
            att.tilt_kp_max = math.inf
            # gravity-only tilt reference, while the specific force is close to g
            fn = math.sqrt(fx * fx + fy * fy + fz * fz)
            if abs(fn - G_MPS2) < self.params.ekf.accel_gravity_gate_mps2:
                a_w = (
                    r[0] * fx + r[1] * fy + r[2] * fz,
                    r[3] * fx + r[4] * fy + r[5] * fz,
                    r[6] * fx + r[7] * fy + r[8] * fz,
                )
                e = att.set_tilt_error(a_w, (0.0, 0.0, -1.0))
                self._track_tilt(e, dt)
            else:
                att.eps_tilt = (0.0, 0.0, 0.0)
        self.body_rate_frd = self.gyro_lp.apply(att.propagate(w, dt), dt)
        r = att.r
        an = r[0] * fx + r[1] * fy + r[2] * fz
        ae = r[3] * fx + r[4] * fy + r[5] * fz
        ad = r[6] * fx + r[7] * fy + r[8] * fz
        c = self.cum_rf
        c[0] += an * dt
        c[1] += ae * dt
        c[2] += ad * dt
        if self.pos_ready:
            ne, d = self.kf_ne, self.kf_d
            # process noise: the accelerometer's own (small) plus what an attitude error leaks
            # into R f when the vehicle manoeuvres (an error's leak grows with the tilt rates)
            az = ad + G_MPS2
            k = self._q_gain
            ne.q_v = d.q_v = self._q_v0 + k * (an * an + ae * ae + az * az)
            ne.predict((an, ae), dt)
            d.predict((ad + G_MPS2,), dt)
            # the output predictor integrates the same input (bias removed) and follows the KF
            a_o = (an - ne.b[0], ae - ne.b[1], ad + G_MPS2 - d.b[0])
            self.out.step(a_o, self.kf_position_ned(), self.kf_velocity_ned(), dt)
            self.history.append(
                [t, ne.p[0], ne.p[1], d.p[0], ne.v[0], ne.v[1], d.v[0], c[0], c[1], c[2]]
            )
            if flags & HIL_SENSOR_BARO:
                self._baro_sample(m, t)
        self._state_cache = None

    def _track_tilt(self, e: float, dt: float) -> None:
        a = min(1.0, dt / TILT_LP_TAU_S)
        self.tilt_err_ms += a * (e * e - self.tilt_err_ms)

    # ------------------------------------------------------------------ barometer
    def _baro_sample(self, m: ImuMeasurement, t: int) -> None:
        p_hpa = m.abs_pressure_hpa
        if math.isfinite(p_hpa) and p_hpa > 0.0:
            alt = alt_m_from_pressure_hpa(p_hpa)
        elif math.isfinite(m.pressure_alt_m):
            alt = m.pressure_alt_m
        else:
            self.counters["rejected_nonfinite"] += 1
            return
        self.baro_sum += alt
        self.baro_n += 1
        if self.last_baro_fusion_usec < 0:
            self.last_baro_fusion_usec = t
        if (t - self.last_baro_fusion_usec) * 1e-6 * self.params.ekf.baro_fusion_hz < 1.0:
            return
        alt = self.baro_sum / self.baro_n
        self.baro_sum, self.baro_n = 0.0, 0
        self.last_baro_fusion_usec = t
        assert self._origin is not None
        z = self._origin.alt_m - alt  # barometric down-position, m
        d = self.kf_d
        r_var = self.params.ekf.baro_noise_m**2
        if not self.baro_ready:
            d.c[0] = z - d.p[0]
            d.p33 = r_var + d.p00
            d.p03 = d.p13 = d.p23 = 0.0
            self.baro_ready = True
            return
        y = z - d.predicted(H_BARO, 0)
        s = d.innovation_variance(H_BARO, r_var)
        gate = self.gates["baro"]
        if gate.check(test_ratio(y, s, gate.sigma), t):
            d.update(H_BARO, [y], r_var)
            self.counters["baro_fusions"] += 1
        elif gate.failing_for_s(t) > self._hp.gate_fail_s:
            # the offset moved (weather, a reset of the plant's baro): re-anchor it to the estimate
            d.c[0] = z - d.p[0]
            d.p33 = r_var + d.p00
            gate.clear()
            self.counters["resets"] += 1
            self._latch("baro innovations beyond gate: offset reset", t)

    # ------------------------------------------------------------------ GPS
    def on_gps(self, m: GpsMeasurement) -> None:
        t = m.time_usec
        v = m.vel_ned_mps
        if not math.isfinite(m.lat_deg + m.lon_deg + m.alt_m + v[0] + v[1] + v[2]):
            self.counters["rejected_nonfinite"] += 1
            return
        if not gps_fix_usable(m):
            self.counters["rejected_no_fix"] += 1
            return
        if not self.aligned:
            return
        self.counters["gps"] += 1
        self.last_gps_usec = t
        self.last_time_usec = max(self.last_time_usec, t)
        if self._origin is None:
            self._origin = GeoOrigin(m.lat_deg, m.lon_deg, m.alt_m)
        pn, pe, pd = self._origin.geodetic_to_ned(m.lat_deg, m.lon_deg, m.alt_m)
        p = self.params.ekf
        eph = m.eph_m if math.isfinite(m.eph_m) else 0.0
        epv = m.epv_m if math.isfinite(m.epv_m) else 0.0
        r_pos = max(eph, p.gps_pos_noise_min_m) ** 2
        r_alt = max(epv, p.gps_alt_noise_min_m) ** 2
        r_vel = p.gps_vel_noise_mps**2
        if not self.pos_ready:
            if self._truth_pv is not None:  # the experiment's known initial state
                s = self._truth_pv
                pos = self._origin.geodetic_to_ned(s.lat_deg, s.lon_deg, s.alt_m)
                q = TRUTH_INIT_STD_M**2  # the wire's quantisation (degE7, mm, cm/s)
                self._init_position(pos, s.vel_ned_mps, q, q, q)
            else:
                self._init_position((pn, pe, pd), v, r_pos, r_alt, r_vel)
            return
        t_meas = t - int(p.gps_delay_s * 1e6)
        past = self._history_at(t_meas)
        ne, d = self.kf_ne, self.kf_d
        before = (ne.p[0], ne.p[1], d.p[0], ne.v[0], ne.v[1], d.v[0])
        hp = self._hp
        reset = False
        # horizontal position
        yn, ye = pn - past[1], pe - past[2]
        s = ne.innovation_variance(H_POS, r_pos)
        g = self.gates["gps_pos"]
        if g.check(max(test_ratio(yn, s, g.sigma), test_ratio(ye, s, g.sigma)), t):
            ne.update(H_POS, [yn, ye], r_pos)
        elif g.failing_for_s(t) > hp.gate_fail_s:
            reset = True
        # altitude
        y = pd - past[3]
        s = d.innovation_variance(H_POS, r_alt)
        g = self.gates["gps_alt"]
        if g.check(test_ratio(y, s, g.sigma), t):
            d.update(H_POS, [y], r_alt)
        elif g.failing_for_s(t) > hp.gate_fail_s:
            reset = True
        # velocity
        yn, ye, yd = v[0] - past[4], v[1] - past[5], v[2] - past[6]
        s_ne = ne.innovation_variance(H_VEL, r_vel)
        s_d = d.innovation_variance(H_VEL, r_vel)
        g = self.gates["gps_vel"]
        ratio = max(
            test_ratio(yn, s_ne, g.sigma),
            test_ratio(ye, s_ne, g.sigma),
            test_ratio(yd, s_d, g.sigma),
        )
        if g.check(ratio, t):
            ne.update(H_VEL, [yn, ye], r_vel)
            d.update(H_VEL, [yd], r_vel)
        elif g.failing_for_s(t) > hp.gate_fail_s:
            reset = True
        ne.clamp_bias(2.0)
        d.clamp_bias(2.0)
        if reset:
            self.counters["resets"] += 1
            p0, v0 = self.kf_position_ned(), self.kf_velocity_ned()
            self._init_position((pn, pe, pd), v, r_pos, r_alt, r_vel)
            # a reset is a jump, not a correction to spread (EKF2 moves its output too)
            self.out.shift(
                [a - b for a, b in zip(self.kf_position_ned(), p0, strict=True)],
                [a - b for a, b in zip(self.kf_velocity_ned(), v0, strict=True)],
            )
            self._latch("GPS innovations beyond gate: position/velocity reset to GPS", t)
        else:
            after = (ne.p[0], ne.p[1], d.p[0], ne.v[0], ne.v[1], d.v[0])
            delta = [a - b for a, b in zip(after, before, strict=True)]
            for h in reversed(self.history):
                if h[0] < t_meas:
                    break
                for i in range(6):
                    h[i + 1] += delta[i]
        self._gps_tilt(t, t_meas, v, past)
        self._state_cache = None

    def _init_position(self, pos, vel, r_pos, r_alt, r_vel) -> None:
        b_var = self.params.ekf.accel_bias_init_std_mps2**2
        self.kf_ne.init([pos[0], pos[1]], [vel[0], vel[1]], r_pos, r_vel, b_var, 0.0)
        c = self.kf_d.c[0] if self.baro_ready else 0.0
        c_var = self.kf_d.p33 if self.baro_ready else 0.0
        self.kf_d.init([pos[2]], [vel[2]], r_alt, r_vel, b_var, c_var, c=[c])
        self.baro_ready = False  # re-anchor the baro offset to the new altitude
        self.pos_ready = True
        self.history.clear()
        for g in self.gates.values():
            g.clear()

    def _history_at(self, t_meas: int) -> list[float]:
        """The newest stored estimate not after t_meas (the oldest if all are later)."""
        h = self.history
        if not h:
            ne, d, c = self.kf_ne, self.kf_d, self.cum_rf
            return [t_meas, ne.p[0], ne.p[1], d.p[0], ne.v[0], ne.v[1], d.v[0], *c]
        for e in reversed(h):
            if e[0] <= t_meas:
                return e
        return h[0]

    def _gps_tilt(self, t: int, t_meas: int, vel, past: list[float]) -> None:
        """GPS-aided tilt: the specific-force integral over a window must equal dv - g dt."""
        cum = (past[7], past[8], past[9])
        gh = self.gps_hist
        gh.append((t_meas, tuple(vel), cum))
        window_us = self.params.ekf.gps_tilt_window_s * 1e6
        old = None
        for e in gh:
            if t_meas - e[0] >= window_us:
                old = e
            else:
                break
        if old is None:
            return
        while gh and gh[0] is not old:
            gh.popleft()
        dt = (t_meas - old[0]) * 1e-6
        a_w = (cum[0] - old[2][0], cum[1] - old[2][1], cum[2] - old[2][2])
        b_w = (vel[0] - old[1][0], vel[1] - old[1][1], vel[2] - old[1][2] - G_MPS2 * dt)
        e = self.att.set_tilt_error(a_w, b_w)
        self._track_tilt(e, 0.1)
        self.gps_tilt_until_usec = t + int(self._hp.gps_timeout_s * 1e6)
        # the reference lags by about half the window plus the delay plus one GPS interval:
        # keep gain x lag below ~0.5 rad or the correction loop oscillates
        lag_s = 0.5 * dt + (t - t_meas) * 1e-6 + (t - self.last_gps_tilt_usec) * 1e-6
        self.last_gps_tilt_usec = t
        self.att.tilt_kp_max = 0.5 / max(lag_s, 1e-3)

    # ------------------------------------------------------------------ unused inputs
    def on_state_quaternion(self, m: StateQuaternionMeasurement) -> None:
        # Kept only to start on (ekf.initial_attitude/initial_position = "truth"), never fused.
        p = self.params.ekf
        if not self.aligned and p.initial_attitude == "truth":
            self._truth_q = m.q_ned_frd
        if not self.pos_ready and p.initial_position == "truth":
            self._truth_pv = m

    def on_odometry(self, m: OdometryMeasurement) -> None:
        return None

    # ------------------------------------------------------------------ outputs
    def kf_position_ned(self) -> tuple[float, float, float]:
        """The Kalman filter's position (m, NED): steps at each fusion."""
        return (self.kf_ne.p[0], self.kf_ne.p[1], self.kf_d.p[0])

    def kf_velocity_ned(self) -> tuple[float, float, float]:
        return (self.kf_ne.v[0], self.kf_ne.v[1], self.kf_d.v[0])

    def position_ned(self) -> tuple[float, float, float]:
        """What the controller sees (m, NED): the output predictor's, unless switched off."""
        o = self.out
        if self.params.output.predictor and o.ready:
            return (o.p[0], o.p[1], o.p[2])
        return self.kf_position_ned()

    def velocity_ned(self) -> tuple[float, float, float]:
        o = self.out
        if self.params.output.predictor and o.ready:
            return (o.v[0], o.v[1], o.v[2])
        return self.kf_velocity_ned()

    def state(self) -> VehicleState:
        if self._state_cache is None:
            self._state_cache = vehicle_state_from_ned(
                self.position_ned(), self.velocity_ned(), self.att.q, self.body_rate_frd
            )
        return self._state_cache

    def health(self, now_usec: int | None = None) -> EstimatorHealth:
        hp = self._hp
        now = max(self.last_time_usec, now_usec or 0)
        ne, d = self.kf_ne, self.kf_d
        pos_std = math.sqrt(max(ne.p00, d.p00, 0.0))
        vel_std = math.sqrt(max(ne.p11, d.p11, 0.0))
        att_std = math.sqrt(self.tilt_err_ms)
        reason = ""
        finite = ne.healthy() and d.healthy() and math.isfinite(sum(self.att.q))
        if not self.aligned:
            reason = "waiting for IMU and magnetometer to align"
        elif age_s(now, self.last_imu_usec) > hp.imu_timeout_s:
            reason = f"no IMU for {age_s(now, self.last_imu_usec):.3f} s"
        elif not self.pos_ready:
            reason = "waiting for a GPS 3D fix"
        elif age_s(now, self.last_gps_usec) > hp.gps_timeout_s:
            reason = f"no GPS for {age_s(now, self.last_gps_usec):.2f} s"
        elif not finite:
            reason = "estimate not finite"
        elif pos_std > hp.max_position_std_m:
            reason = f"position std {pos_std:.2f} m > {hp.max_position_std_m} m"
        elif vel_std > hp.max_velocity_std_mps:
            reason = f"velocity std {vel_std:.2f} m/s > {hp.max_velocity_std_mps} m/s"
        elif att_std > hp.max_tilt_error_rad:
            reason = f"attitude disagrees with accelerometer/GPS by {att_std:.2f} rad"
        else:
            for k, g in self.gates.items():
                if g.failing_for_s(now) > hp.gate_fail_s:
                    reason = f"{k} innovations beyond gate for {g.failing_for_s(now):.2f} s"
                    break
        if not reason and now < self.latched_until_usec:
            reason = self.latched_reason
        counters = dict(self.counters)
        for k, g in self.gates.items():
            counters[f"rejected_{k}"] = g.rejected
        return EstimatorHealth(
            valid=not reason,
            reason=reason,
            position_std_m=pos_std,
            velocity_std_mps=vel_std,
            attitude_std_rad=att_std,
            test_ratios={k: g.test_ratio for k, g in self.gates.items()},
            counters=counters,
            time_usec=now,
        )
