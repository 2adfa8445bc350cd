"""Synthetic sensor streams from known trajectories, for tests and the benchmark.

Not a plant: kinematics only (position, velocity, acceleration and yaw are given; the attitude
is the one a multirotor needs, thrust along -body z FRD, to produce that acceleration), with
seeded sensor noise and biases. MAVLink frames (NED/FRD) and SI units, as HIL_SENSOR/HIL_GPS.
"""

from __future__ import annotations

import math
import random
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from autopilot.estimation.measurements import GpsMeasurement, ImuMeasurement
from quadsil.atmosphere import pressure_hpa_from_alt_m, temperature_c_from_alt_m
from quadsil.frames import GeoOrigin
from quadsil.mav import G0_MPS2
from quadsil.wire import HIL_SENSOR_ACCEL, HIL_SENSOR_BARO, HIL_SENSOR_GYRO, HIL_SENSOR_MAG

G = G0_MPS2
V3 = tuple[float, float, float]
# kinematics at t: (position NED m, velocity NED m/s, acceleration NED m/s^2, yaw rad)
Kinematics = Callable[[float], tuple[V3, V3, V3, float]]


@dataclass(frozen=True)
class SensorNoise:
    """1-sigma white noise per sample and constant biases (PX4 SITL-like magnitudes)."""

    accel_std_mps2: float = 0.05
    accel_bias_mps2: V3 = (0.05, -0.04, 0.08)
    gyro_std_radps: float = 0.005
    gyro_bias_radps: V3 = (0.004, -0.003, 0.002)
    mag_std_gauss: float = 0.003
    mag_field_ned_gauss: V3 = (0.21, 0.015, 0.43)  # simplant's default (Zurich)
    baro_std_m: float = 0.1
    baro_bias_m: float = 1.5
    gps_pos_std_m: float = 0.3
    gps_alt_std_m: float = 0.5
    gps_vel_std_mps: float = 0.05
    gps_delay_s: float = 0.0
    imu_hz: float = 500.0
    gps_hz: float = 10.0

    @staticmethod
    def ideal() -> SensorNoise:
        z = (0.0, 0.0, 0.0)
        tiny = 1e-6
        return SensorNoise(
            0.0, z, 0.0, z, 0.0, baro_std_m=0.0, baro_bias_m=0.0,
            gps_pos_std_m=tiny, gps_alt_std_m=tiny, gps_vel_std_mps=tiny,
        )  # fmt: skip


def hover(pos: V3 = (0.0, 0.0, -2.0), yaw: float = 0.3) -> Kinematics:
    return lambda t: (pos, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), yaw)


def circle(radius_m: float = 2.0, omega_radps: float = 1.0, alt_m: float = 2.0) -> Kinematics:
    """Horizontal circle about the origin at constant speed, nose along the velocity."""

    def k(t: float):
        c, s = math.cos(omega_radps * t), math.sin(omega_radps * t)
        r, w = radius_m, omega_radps
        pos = (r * c, r * s, -alt_m)
        vel = (-r * w * s, r * w * c, 0.0)
        acc = (-r * w * w * c, -r * w * w * s, 0.0)
        return pos, vel, acc, math.atan2(vel[1], vel[0])

    return k


def attitude_from_accel(acc_ned: V3, yaw: float) -> tuple[V3, V3, V3]:
    """Rows of R_ned_frd for a multirotor producing acc_ned with heading yaw."""
    fx, fy, fz = acc_ned[0], acc_ned[1], acc_ned[2] - G  # specific force, world
    n = math.sqrt(fx * fx + fy * fy + fz * fz)
    zb = (-fx / n, -fy / n, -fz / n)
    xc = (math.cos(yaw), math.sin(yaw), 0.0)
    yb = _unit(_cross(zb, xc))
    xb = _cross(yb, zb)
    return ((xb[0], yb[0], zb[0]), (xb[1], yb[1], zb[1]), (xb[2], yb[2], zb[2]))


def quat_from_rotmat(r: tuple[V3, V3, V3]) -> tuple[float, float, float, float]:
    tr = r[0][0] + r[1][1] + r[2][2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s)
    elif r[0][0] > r[1][1] and r[0][0] > r[2][2]:
        s = 2.0 * math.sqrt(1.0 + r[0][0] - r[1][1] - r[2][2])
        q = ((r[2][1] - r[1][2]) / s, 0.25 * s, (r[0][1] + r[1][0]) / s, (r[0][2] + r[2][0]) / s)
    elif r[1][1] > r[2][2]:
        s = 2.0 * math.sqrt(1.0 + r[1][1] - r[0][0] - r[2][2])
        q = ((r[0][2] - r[2][0]) / s, (r[0][1] + r[1][0]) / s, 0.25 * s, (r[1][2] + r[2][1]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r[2][2] - r[0][0] - r[1][1])
        q = ((r[1][0] - r[0][1]) / s, (r[0][2] + r[2][0]) / s, (r[1][2] + r[2][1]) / s, 0.25 * s)
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


@dataclass(frozen=True)
class Truth:
    time_usec: int
    position_ned_m: V3
    velocity_ned_mps: V3
    rotmat_ned_frd: tuple[V3, V3, V3]
    q_ned_frd: tuple[float, float, float, float]
    body_rate_frd_radps: V3


def stream(
    kin: Kinematics,
    duration_s: float,
    noise: SensorNoise | None = None,
    seed: int = 1,
    origin: GeoOrigin | None = None,
    fixed_rotmat: tuple[V3, V3, V3] | None = None,
) -> Iterator[tuple[Truth, ImuMeasurement, GpsMeasurement | None]]:
    """Per IMU sample: (truth, HIL_SENSOR, HIL_GPS or None). `fixed_rotmat` holds that attitude
    (then the accelerometer reads gravity only, as on a test stand)."""
    nz = noise or SensorNoise()
    rng = random.Random(seed)
    home = origin or GeoOrigin()
    dt = 1.0 / nz.imu_hz
    n = round(duration_s * nz.imu_hz)
    gps_every = max(1, round(nz.imu_hz / nz.gps_hz))
    delay_n = round(nz.gps_delay_s * nz.imu_hz)
    past: deque[tuple[V3, V3]] = deque(maxlen=delay_n + 1)
    flags = HIL_SENSOR_ACCEL | HIL_SENSOR_GYRO | HIL_SENSOR_MAG | HIL_SENSOR_BARO

    def rot_at(t: float) -> tuple[V3, V3, V3]:
        if fixed_rotmat is not None:
            return fixed_rotmat
        _, _, acc, yaw = kin(t)
        return attitude_from_accel(acc, yaw)

    def gauss(s: float) -> float:
        return rng.gauss(0.0, s) if s > 0.0 else 0.0

    for i in range(n):
        t = i * dt
        pos, vel, acc, _ = kin(t)
        if fixed_rotmat is not None:
            acc = (0.0, 0.0, 0.0)
        r = rot_at(t)
        # body rate from R^T dR/dt (central difference), vee of its skew part
        h = 1e-4
        rp, rm = rot_at(t + h), rot_at(t - h)
        dr = [[(rp[a][b] - rm[a][b]) / (2 * h) for b in range(3)] for a in range(3)]
        s = [[sum(r[k][a] * dr[k][b] for k in range(3)) for b in range(3)] for a in range(3)]
        omega = (0.5 * (s[2][1] - s[1][2]), 0.5 * (s[0][2] - s[2][0]), 0.5 * (s[1][0] - s[0][1]))
        fw = (acc[0], acc[1], acc[2] - G)
        f = tuple(sum(r[k][a] * fw[k] for k in range(3)) for a in range(3))
        mb = tuple(sum(r[k][a] * nz.mag_field_ned_gauss[k] for k in range(3)) for a in range(3))
        alt = home.alt_m - pos[2] + nz.baro_bias_m + gauss(nz.baro_std_m)
        t_usec = round(t * 1e6)
        imu = ImuMeasurement(
            time_usec=t_usec,
            accel_frd_mps2=tuple(f[a] + nz.accel_bias_mps2[a] + gauss(nz.accel_std_mps2)
                                 for a in range(3)),  # type: ignore[arg-type]
            gyro_frd_radps=tuple(omega[a] + nz.gyro_bias_radps[a] + gauss(nz.gyro_std_radps)
                                 for a in range(3)),  # type: ignore[arg-type]
            mag_frd_gauss=tuple(mb[a] + gauss(nz.mag_std_gauss) for a in range(3)),  # type: ignore[arg-type]
            abs_pressure_hpa=pressure_hpa_from_alt_m(alt),
            pressure_alt_m=alt,
            temperature_c=temperature_c_from_alt_m(alt),
            fields_updated=flags,
        )  # fmt: skip
        past.append((pos, vel))
        gps = None
        if i % gps_every == 0 and i >= delay_n:
            gpos, gvel = past[0]  # the state delay_n samples ago
            lat, lon, galt = home.ned_to_geodetic(
                gpos[0] + gauss(nz.gps_pos_std_m),
                gpos[1] + gauss(nz.gps_pos_std_m),
                gpos[2] + gauss(nz.gps_alt_std_m),
            )
            gps = GpsMeasurement(
                time_usec=t_usec,
                lat_deg=lat,
                lon_deg=lon,
                alt_m=galt,
                vel_ned_mps=tuple(gvel[a] + gauss(nz.gps_vel_std_mps) for a in range(3)),  # type: ignore[arg-type]
                eph_m=nz.gps_pos_std_m,
                epv_m=nz.gps_alt_std_m,
                fix_type=3,
                satellites_visible=12,
            )
        truth = Truth(t_usec, pos, vel, r, quat_from_rotmat(r), omega)  # type: ignore[arg-type]
        yield truth, imu, gps


def _cross(a: V3, b: V3) -> V3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _unit(a: V3) -> V3:
    n = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    return (a[0] / n, a[1] / n, a[2] / n)


def bench(n: int = 20000) -> dict[str, float]:
    """Per-sample cost (us) of the default estimator: on_imu, state(), health() (what the
    500 Hz loop calls per IMU sample) and on_gps (10 Hz). Prints it."""
    from autopilot.estimation import make_estimator

    samples = list(stream(circle(), n / 500.0))
    est = make_estimator("ekf")
    t_imu = t_gps = t_state = t_health = 0.0
    n_gps = 0
    for _, imu, gps in samples:
        t0 = time.perf_counter()
        est.on_imu(imu)
        t1 = time.perf_counter()
        est.state()
        t2 = time.perf_counter()
        est.health()
        t_health += time.perf_counter() - t2
        t_imu += t1 - t0
        t_state += t2 - t1
        if gps is not None:
            t3 = time.perf_counter()
            est.on_gps(gps)
            t_gps += time.perf_counter() - t3
            n_gps += 1
    out = {
        "on_imu_us": t_imu / len(samples) * 1e6,
        "state_us": t_state / len(samples) * 1e6,
        "health_us": t_health / len(samples) * 1e6,
        "on_gps_us": t_gps / max(n_gps, 1) * 1e6,
    }
    print("estimator 'ekf' per-sample cost: " + ", ".join(f"{k} {v:.1f}" for k, v in out.items()))
    return out


if __name__ == "__main__":
    bench()
