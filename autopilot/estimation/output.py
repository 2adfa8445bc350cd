"""What the controller is fed: a smooth, current state (PX4 EKF2's output predictor) and a
low-passed gyro (PX4's IMU_GYRO_CUTOFF).

`OutputPredictor`: the Kalman filter steps its position/velocity at every fusion (GPS at 10 Hz,
ODOMETRY at the loop rate): corrections of ~1 cm/s that a high-gain position loop amplifies and
the attitude command filter differentiates twice. As in EKF2's `calculateOutputStates` /
`correctOutputStates`, a second inertial solution is integrated from the same IMU input (the
accelerometer rotated to NED, the filter's bias removed, plus g), and pulled toward the filter's
state by a complementary filter whose corrections are spread over tau_vel / tau_pos:

    v_o' = a + e_v / tau_v + 0.1 * integral(e_v) / tau_v^2,  e_v = v_kf - v_o
    p_o' = v_o + e_p / tau_p + 0.1 * integral(e_p) / tau_p^2, e_p = p_kf - p_o

(EKF2's PD-plus-small-integral form, here per IMU sample in continuous time). Both solutions
integrate the same input, so e changes only at the filter's corrections: a fusion step of
dv becomes a ramp whose slope is at most dv / tau_v; the output stays continuous. Our filter
already applies a delayed fix's correction at the present (history re-play in `ins.py`), so
the output is corrected against the present estimate, with no loop delay.

`GyroLowPass`: second-order Butterworth biquad per axis (PX4's `math::LowPassFilter2p`, the
filter behind IMU_GYRO_CUTOFF), cut-off 0 = off. Its coefficients follow the IMU rate once
RETUNE_AFTER intervals in a row say it has changed: a lost sample is one long interval, not a
new rate. Re-tuned on every interval, with the Direct Form II state kept from the old
coefficients, one lost sample (4 ms at 500 Hz) threw the filtered rate to 2.8x the true one,
ringing for ~20 ms. When the rate does change, the state is re-primed to the last output, so
the output stays continuous. The paper's controller differentiates no gyro signal itself (its
rate derivatives are analytic or come from the command filter), so PX4's second filter,
IMU_DGYRO_CUTOFF on the D-term's angular acceleration, has no consumer here.
Frames: NED (p, v, a) and body FRD (rates); units in the names.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

# The gyro low-pass re-tunes after this many IMU intervals in a row > 10 % off its rate (16 ms
# at 500 Hz); 20 % loss puts 8 long intervals in a row once in ~400 000.
RETUNE_AFTER = 8


@dataclass(slots=True)
class OutputPredictor:
    """Smooth, current position/velocity (world NED) tracking a Kalman filter's."""

    tau_vel_s: float = 0.4  # PX4 EKF2_TAU_VEL is 0.25 (docs/estimation.md: why 0.35)
    tau_pos_s: float = 0.4  # PX4 EKF2_TAU_POS is 0.25
    p: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    v: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    ready: bool = False
    _ie_v: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # integral of e_v, m
    _ie_p: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # integral of e_p, m s

    def reset(self, p_ned_m, v_ned_mps) -> None:
        """Start at the filter's state (its first fix, a reset to GPS): no correction pending."""
        self.p = [float(c) for c in p_ned_m]
        self.v = [float(c) for c in v_ned_mps]
        self._ie_v = [0.0, 0.0, 0.0]
        self._ie_p = [0.0, 0.0, 0.0]
        self.ready = True

    def shift(self, dp_ned_m, dv_ned_mps) -> None:
        """Move the output with a deliberate jump of the filter (a reset) as PX4's
        resetHorizontalVelocityTo: a reset is not a correction to be spread."""
        for i in range(3):
            self.p[i] += dp_ned_m[i]
            self.v[i] += dv_ned_mps[i]

    def step(self, a_ned_mps2, p_kf_ned_m, v_kf_ned_mps, dt_s: float) -> None:
        """One IMU sample: integrate the input a (m/s^2, gravity and bias removed), then
        correct toward the filter's present state (already propagated by the same a)."""
        if not self.ready:
            self.reset(p_kf_ned_m, v_kf_ned_mps)
            return
        tv = max(self.tau_vel_s, dt_s)
        tp = max(self.tau_pos_s, dt_s)
        kv, kiv = dt_s / tv, 0.1 * dt_s / (tv * tv)
        kp, kip = dt_s / tp, 0.1 * dt_s / (tp * tp)
        p, v, iv, ip = self.p, self.v, self._ie_v, self._ie_p
        h = 0.5 * dt_s * dt_s
        for i in range(3):
            a = a_ned_mps2[i]
            p[i] += v[i] * dt_s + a * h
            v[i] += a * dt_s
            ev = v_kf_ned_mps[i] - v[i]
            ep = p_kf_ned_m[i] - p[i]
            iv[i] += ev * dt_s
            ip[i] += ep * dt_s
            v[i] += kv * ev + kiv * iv[i]
            p[i] += kp * ep + kip * ip[i]

    def tracking_error(self, p_kf_ned_m, v_kf_ned_mps) -> tuple[float, float]:
        """|p_kf - p_o| (m), |v_kf - v_o| (m/s): EKF2's output tracking error."""
        ep = math.dist(p_kf_ned_m, self.p)
        ev = math.dist(v_kf_ned_mps, self.v)
        return ep, ev


@dataclass(slots=True)
class GyroLowPass:
    """Second-order Butterworth low-pass per axis (Direct Form II, as PX4's LowPassFilter2p).
    `cutoff_hz <= 0` or at/above Nyquist: pass-through. The first sample primes the state
    (output = input at rest: no start-up transient)."""

    cutoff_hz: float = 0.0
    sample_hz: float = 500.0
    _b: tuple[float, float, float] = (1.0, 0.0, 0.0)
    _a: tuple[float, float] = (0.0, 0.0)
    _d1: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    _d2: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    _primed: bool = False
    enabled: bool = False
    _off: int = 0  # IMU intervals in a row > 10 % off sample_hz
    _seen: bool = False  # an interval has been seen (until then sample_hz is the nominal)
    _y: tuple[float, ...] = (0.0, 0.0, 0.0)  # last output, rad/s

    def __post_init__(self) -> None:
        self.set(self.cutoff_hz, self.sample_hz)

    def set(self, cutoff_hz: float, sample_hz: float) -> None:
        """Coefficients for this cut-off at this sample rate (the state is kept)."""
        self.cutoff_hz, self.sample_hz = cutoff_hz, sample_hz
        self.enabled = 0.0 < cutoff_hz < 0.5 * sample_hz
        if not self.enabled:
            return
        fr = sample_hz / cutoff_hz
        ohm = math.tan(math.pi / fr)
        c = 1.0 + 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm
        b0 = ohm * ohm / c
        self._b = (b0, 2.0 * b0, b0)
        a2 = (1.0 - 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm) / c
        self._a = (2.0 * (ohm * ohm - 1.0) / c, a2)

    def reset(self) -> None:
        self._primed = False

    def apply(self, x: tuple[float, ...], dt_s: float) -> tuple[float, ...]:
        """Filtered sample (rad/s, body FRD) for the raw sample x, dt_s after the last one. The
        coefficients follow the IMU rate (lockstep at 500 Hz or 1 kHz) once RETUNE_AFTER
        intervals in a row are > 10 % off it; a lost sample is one long interval."""
        if self.cutoff_hz <= 0.0:
            return x
        if dt_s > 0.0 and abs(dt_s * self.sample_hz - 1.0) > 0.1:
            self._off += 1
            # the first interval replaces the nominal rate given at construction, a guess
            if self._off >= RETUNE_AFTER or not self._seen:
                self._off = 0
                self.set(self.cutoff_hz, 1.0 / dt_s)
                if self._primed:
                    self._prime(self._y)  # the old state means nothing to the new coefficients
        elif dt_s > 0.0:
            self._off = 0
        self._seen = self._seen or dt_s > 0.0
        if not self.enabled:
            return x
        b0, b1, b2 = self._b
        d1, d2 = self._d1, self._d2
        if not self._primed:
            self._prime(x)
            self._primed = True
        a1, a2 = self._a
        out = [0.0, 0.0, 0.0]
        for i in range(3):
            d0 = x[i] - d1[i] * a1 - d2[i] * a2
            out[i] = d0 * b0 + d1[i] * b1 + d2[i] * b2
            d2[i] = d1[i]
            d1[i] = d0
        self._y = y = (out[0], out[1], out[2])
        return y

    def _prime(self, y: tuple[float, ...]) -> None:
        """The steady state whose output is y for a constant input y: d = y / (1 + a1 + a2)."""
        a1, a2 = self._a
        for i in range(3):
            self._d1[i] = self._d2[i] = y[i] / (1.0 + a1 + a2)
