"""Sensor models: what HIL_SENSOR and HIL_GPS carry, in MAVLink's frames and SI units.

Accelerometer: specific force f = R^T (a + g e3) (body FRD, m/s^2; (0, 0, -g) at rest level).
Gyroscope: body angular velocity (body FRD, rad/s). Magnetometer: a fixed NED field rotated into
body FRD (gauss). Barometer: ISA pressure at home altitude + z (hPa), the altitude it implies,
and ISA temperature. GPS: the PX4 map projection about the scenario's home, NED velocity.
Each reading = truth + constant bias + white Gaussian noise (1-sigma per sample), seeded.
Mag, baro and GPS have their own rates; between updates the last value is held and its
`fields_updated` bits are clear.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from quadsil import atmosphere, wire
from quadsil.frames import GeoOrigin, enu_to_ned, flu_to_frd, ned_to_enu, rotmat_of_euler
from simplant.config import SensorParams

Vec3 = tuple[float, float, float]


# Not frozen: this record is built every step, and a frozen dataclass's __init__ costs a call
# per field (~10x a plain one). Treat it as read-only (dataclasses.replace for a changed copy).
@dataclass(slots=True)
class ImuSample:
    """One HIL_SENSOR's content (MAVLink frames, SI units as the message wants)."""

    time_usec: int
    accel_frd_mps2: Vec3  # specific force, body FRD
    gyro_frd_radps: Vec3  # body FRD
    mag_frd_gauss: Vec3  # body FRD
    abs_pressure_hpa: float
    diff_pressure_hpa: float
    pressure_alt_m: float  # AMSL, from abs_pressure_hpa through ISA
    temperature_c: float
    fields_updated: int  # quadsil.wire HIL_SENSOR_* bits


# Not frozen: this record is built every step, and a frozen dataclass's __init__ costs a call
# per field (~10x a plain one). Treat it as read-only (dataclasses.replace for a changed copy).
@dataclass(slots=True)
class GpsSample:
    """One HIL_GPS's content (degrees, metres AMSL, NED m/s)."""

    time_usec: int
    lat_deg: float
    lon_deg: float
    alt_m: float  # AMSL
    vel_ned_mps: Vec3
    eph_m: float
    epv_m: float
    fix_type: int
    satellites_visible: int


# Not frozen: this record is built every step, and a frozen dataclass's __init__ costs a call
# per field (~10x a plain one). Treat it as read-only (dataclasses.replace for a changed copy).
@dataclass(slots=True)
class SensorFrame:
    imu: ImuSample
    gps: GpsSample | None  # None unless a GPS fix is due at this sample


class _Normals:
    """Standard normal draws from a numpy Generator, buffered (one numpy call per 4096)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self._buf: list[float] = []

    def __call__(self) -> float:
        if not self._buf:
            self._buf = self._rng.standard_normal(4096).tolist()
        return self._buf.pop()


def _period_us(rate_hz: float) -> int:
    return max(1, round(1e6 / rate_hz))


class SensorModel:
    """Turns true states into sensor frames. `sample(t_s, truth)` once per HIL exchange."""

    def __init__(
        self,
        params: SensorParams,
        home: GeoOrigin,
        gravity_mps2: float,
        rng: np.random.Generator,
        noise: bool = True,
    ) -> None:
        self.params = params
        self.home = home
        self.gravity_mps2 = gravity_mps2
        self._noise_on = bool(noise and params.noise)
        self._n = _Normals(rng)
        self._mag_period = _period_us(params.mag_rate_hz)
        self._baro_period = _period_us(params.baro_rate_hz)
        self._gps_period = _period_us(params.gps_rate_hz)
        self._gps_delay_us = round(params.gps_delay_s * 1e6)
        self.reset()

    def reset(self) -> None:
        """Restart the stream: next sample carries HIL_SENSOR_RESET and every field."""
        self._first = True
        self._next_mag = self._next_baro = self._next_gps = None
        self._mag: Vec3 = (0.0, 0.0, 0.0)
        self._baro = (0.0, 0.0, 0.0, 0.0)  # abs hPa, alt m, temperature C
        self._history: deque[tuple[int, Vec3, Vec3]] = deque()

    def prime(self, truth) -> None:
        """Remember the initial true state, so delayed GPS fixes before t = delay describe it."""
        self._history.append(
            (round(truth.t_s * 1e6), tuple(truth.position_m), tuple(truth.velocity_mps))
        )

    # -- helpers ---------------------------------------------------------------------------
    def _noisy3(self, v: Vec3, sigma: float, bias: Vec3) -> Vec3:
        if not self._noise_on:
            return v
        n = self._n
        return (
            v[0] + bias[0] + sigma * n(),
            v[1] + bias[1] + sigma * n(),
            v[2] + bias[2] + sigma * n(),
        )

    @staticmethod
    def _due(t_us: int, next_us: int | None, period: int) -> tuple[bool, int]:
        if next_us is None:
            return True, t_us + period
        if t_us >= next_us:
            # keep the schedule on its grid; skip missed slots rather than bursting
            k = (t_us - next_us) // period + 1
            return True, next_us + k * period
        return False, next_us

    # -- the readings ----------------------------------------------------------------------
    def sample(self, truth) -> SensorFrame:
        """Sensor frame for a `simplant.plant.PlantState` (reads t_s, position_m,
        velocity_mps, euler_rad, body_rate_radps, accel_mps2)."""
        p = self.params
        t_us = round(truth.t_s * 1e6)
        # body FLU -> world ENU (the truth encoder asks for the same: computed once)
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotmat_of_euler(truth.euler_rad)

        def to_body(v: Vec3) -> Vec3:  # world ENU -> body FLU: R^T v
            return (
                r00 * v[0] + r10 * v[1] + r20 * v[2],
                r01 * v[0] + r11 * v[1] + r21 * v[2],
                r02 * v[0] + r12 * v[1] + r22 * v[2],
            )

        a = truth.accel_mps2
        f_flu = to_body((a[0], a[1], a[2] + self.gravity_mps2))
        accel = self._noisy3(flu_to_frd(f_flu), p.accel_noise_mps2, p.accel_bias_mps2)
        gyro = self._noisy3(
            flu_to_frd(truth.body_rate_radps), p.gyro_noise_radps, p.gyro_bias_radps
        )
        fields = wire.HIL_SENSOR_ACCEL | wire.HIL_SENSOR_GYRO
        if self._first:
            fields |= wire.HIL_SENSOR_RESET
            self._first = False

        due, self._next_mag = self._due(t_us, self._next_mag, self._mag_period)
        if due:
            m_flu = to_body(ned_to_enu(p.mag_field_ned_gauss))
            self._mag = self._noisy3(flu_to_frd(m_flu), p.mag_noise_gauss, p.mag_bias_gauss)
            fields |= wire.HIL_SENSOR_MAG

        due, self._next_baro = self._due(t_us, self._next_baro, self._baro_period)
        if due:
            alt = self.home.alt_m + truth.position_m[2]
            pres = atmosphere.pressure_hpa_from_alt_m(alt)
            temp = atmosphere.temperature_c_from_alt_m(alt)
            if self._noise_on:
                pres += p.baro_bias_hpa + p.baro_noise_hpa * self._n()
                temp += p.temperature_noise_c * self._n()
            self._baro = (pres, atmosphere.alt_m_from_pressure_hpa(pres), temp, 0.0)
            fields |= wire.HIL_SENSOR_BARO

        imu = ImuSample(
            time_usec=t_us,
            accel_frd_mps2=accel,
            gyro_frd_radps=gyro,
            mag_frd_gauss=self._mag,
            abs_pressure_hpa=self._baro[0],
            diff_pressure_hpa=0.0,
            pressure_alt_m=self._baro[1],
            temperature_c=self._baro[2],
            fields_updated=fields,
        )
        return SensorFrame(imu=imu, gps=self._gps(t_us, truth))

    def _gps(self, t_us: int, truth) -> GpsSample | None:
        p = self.params
        hist = self._history
        hist.append((t_us, tuple(truth.position_m), tuple(truth.velocity_mps)))
        due, self._next_gps = self._due(t_us, self._next_gps, self._gps_period)
        # keep exactly what a delayed fix may still need: the newest entry at or before
        # t - delay, and everything after it
        target = t_us - self._gps_delay_us
        while len(hist) > 1 and hist[1][0] <= target:
            hist.popleft()
        if not due:
            return None
        _, pos, vel = hist[0]
        if self._noise_on:
            n, sh, sv = self._n, p.gps_horizontal_noise_m, p.gps_vertical_noise_m
            pos = (pos[0] + sh * n(), pos[1] + sh * n(), pos[2] + sv * n())
            sw = p.gps_velocity_noise_mps
            vel = (vel[0] + sw * n(), vel[1] + sw * n(), vel[2] + sw * n())
        lat, lon, alt = self.home.ned_to_geodetic(*enu_to_ned(pos))
        return GpsSample(
            time_usec=t_us,
            lat_deg=lat,
            lon_deg=lon,
            alt_m=alt,
            vel_ned_mps=enu_to_ned(vel),
            eph_m=p.gps_eph_m,
            epv_m=p.gps_epv_m,
            fix_type=p.gps_fix_type,
            satellites_visible=p.gps_satellites,
        )
