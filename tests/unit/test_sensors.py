"""Every HIL_SENSOR / HIL_GPS field's unit and frame at known states; rates, delay, noise."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from quadsil import frames, wire
from simplant.config import GroundParams, Scenario, SensorParams, UncertaintyParams
from simplant.plant import Plant

M, G = 0.8, 9.81
HOVER = (M * G, 0.0, 0.0, 0.0)
FIELD_NED = (0.21, 0.015, 0.43)


def calm(**changes) -> Scenario:
    base = dataclasses.replace(
        Scenario(),
        uncertainty=UncertaintyParams(enabled=False),
        disturbance=dataclasses.replace(Scenario().disturbance, model="off"),
    )
    return dataclasses.replace(base, **changes)


def at(euler_deg=(0.0, 0.0, 0.0), position=(0.0, 0.0, 0.0), **sc) -> Plant:
    ini = dataclasses.replace(Scenario().initial, position_m=position, euler_deg=euler_deg)
    return Plant(scenario=calm(initial=ini, **sc), ideal=True)


def test_hover_accel_is_minus_g_in_frd_and_gyro_zero():
    p = at()
    p.step(HOVER, 0.004)
    imu = p.sample_sensors().imu
    assert imu.accel_frd_mps2 == pytest.approx((0.0, 0.0, -G), abs=1e-9)
    assert imu.gyro_frd_radps == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    assert imu.time_usec == 4000
    assert imu.diff_pressure_hpa == 0.0


def test_free_fall_reads_zero_specific_force_and_resting_on_ground_reads_g():
    p = at()
    p.step((0.0, 0.0, 0.0, 0.0), 0.004)
    assert p.sample_sensors().imu.accel_frd_mps2 == pytest.approx((0, 0, 0), abs=1e-9)
    p = at(ground=GroundParams(enabled=True))
    st = p.step((1.0, 0.0, 0.0, 0.0), 0.004)
    assert st.on_ground
    assert p.sample_sensors().imu.accel_frd_mps2 == pytest.approx((0, 0, -G), abs=1e-9)


def test_tilted_hover_accel_and_rolling_gyro_in_body_frd():
    # rolled right wing down by 30 deg with thrust u1: specific force is thrust / m along
    # body -z_frd; and gravity does not appear (an accelerometer cannot see it in flight)
    p = at(euler_deg=(30.0, 0.0, 0.0))
    p.step((6.0, 0.0, 0.0, 0.0), 0.001)
    imu = p.sample_sensors().imu
    assert imu.accel_frd_mps2 == pytest.approx((0.0, 0.0, -6.0 / M), abs=1e-9)
    # roll rate +0.5 rad/s about FLU x is +0.5 about FRD x; yaw FLU +z is FRD -z
    ini = dataclasses.replace(Scenario().initial, omega_radps=(0.5, 0.0, -0.2))
    p = Plant(scenario=calm(initial=ini), ideal=True)
    st = p.step(HOVER, 0.001)
    g = p.sample_sensors().imu.gyro_frd_radps
    bx, by, bz = st.body_rate_radps
    assert g == pytest.approx((bx, -by, -bz))
    assert g[0] == pytest.approx(0.5, abs=1e-2) and g[2] == pytest.approx(0.2, abs=1e-2)


@pytest.mark.parametrize(
    "euler_deg, expected",
    [
        ((0.0, 0.0, 90.0), FIELD_NED),  # facing north: FRD = NED
        ((0.0, 0.0, 0.0), (0.015, -0.21, 0.43)),  # facing east: x=E, y=S, z=D
        ((0.0, 0.0, 180.0), (-0.015, 0.21, 0.43)),  # facing west
    ],
)
def test_mag_is_the_ned_field_rotated_into_body_frd(euler_deg, expected):
    p = at(euler_deg=euler_deg)
    imu = p.sample_sensors().imu
    assert imu.mag_frd_gauss == pytest.approx(expected, abs=1e-12)
    assert imu.fields_updated & wire.HIL_SENSOR_MAG == wire.HIL_SENSOR_MAG


def test_mag_rolled_and_pitched_matches_independent_rotation():
    eta = (25.0, -10.0, 70.0)
    p = at(euler_deg=eta)
    mag = p.sample_sensors().imu.mag_frd_gauss
    rpy = frames.euler_internal_to_ned(np.radians(eta))
    r_ned_frd = np.array(frames.quat_to_rotmat(frames.euler_to_quat(*rpy)))
    assert mag == pytest.approx(tuple(r_ned_frd.T @ FIELD_NED), abs=1e-12)
    assert np.linalg.norm(mag) == pytest.approx(np.linalg.norm(FIELD_NED))


def test_baro_is_isa_at_home_altitude_plus_z():
    p = at(position=(0.0, 0.0, 12.0))
    imu = p.sample_sensors().imu
    alt = 488.0 + 12.0
    # ISA troposphere written out independently: p = 1013.25 (1 - 0.0065 h / 288.15)^5.2559
    assert imu.abs_pressure_hpa == pytest.approx(
        1013.25 * (1 - 0.0065 * alt / 288.15) ** 5.2559, rel=1e-5
    )
    assert 950.0 < imu.abs_pressure_hpa < 960.0
    assert imu.pressure_alt_m == pytest.approx(alt, abs=1e-6)
    assert imu.temperature_c == pytest.approx(15.0 - 0.0065 * alt, abs=1e-9)
    # going up 10 m lowers the pressure by about rho g dh = 1.17 hPa... per 10 m: ~1.1 hPa
    p2 = at(position=(0.0, 0.0, 22.0))
    dp = imu.abs_pressure_hpa - p2.sample_sensors().imu.abs_pressure_hpa
    assert dp == pytest.approx(1.13, abs=0.05)


def test_fields_updated_bits_and_rates():
    p = at()
    imu0 = p.sample_sensors().imu
    first = imu0.fields_updated
    everything = wire.HIL_SENSOR_ACCEL | wire.HIL_SENSOR_GYRO | wire.HIL_SENSOR_MAG
    assert first == everything | wire.HIL_SENSOR_BARO | wire.HIL_SENSOR_RESET
    counts = {"mag": 0, "baro": 0, "gps": 0, "reset": 0}
    last_mag = imu0.mag_frd_gauss
    for _ in range(250):  # one second of 250 Hz HIL exchanges
        p.step(HOVER, 0.004)
        fr = p.sample_sensors()
        f = fr.imu.fields_updated
        assert f & wire.HIL_SENSOR_ACCEL and f & wire.HIL_SENSOR_GYRO
        counts["mag"] += bool(f & wire.HIL_SENSOR_MAG)
        counts["baro"] += bool(f & wire.HIL_SENSOR_BARO)
        counts["reset"] += bool(f & wire.HIL_SENSOR_RESET)
        counts["gps"] += fr.gps is not None
        if not f & wire.HIL_SENSOR_MAG:
            assert fr.imu.mag_frd_gauss == last_mag  # held
        last_mag = fr.imu.mag_frd_gauss
    assert counts == {"mag": 100, "baro": 50, "gps": 10, "reset": 0}
    p.reset()
    assert p.sample_sensors().imu.fields_updated & wire.HIL_SENSOR_RESET


def test_gps_position_velocity_and_delay():
    delay = 0.1
    sensors = dataclasses.replace(SensorParams(), gps_delay_s=delay)
    ini = dataclasses.replace(
        Scenario().initial, position_m=(2.0, 1.0, 5.0), velocity_mps=(1.0, -0.5, 0.0)
    )
    p = Plant(scenario=calm(initial=ini, sensors=sensors), ideal=True)
    home = frames.GeoOrigin()
    fixes = []
    for _ in range(500):
        st = p.step(HOVER, 0.004)
        fr = p.sample_sensors()
        if fr.gps is not None:
            fixes.append((st.t_s, fr.gps))
    assert len(fixes) == 20
    for t, g in fixes[2:]:
        n, e, d = home.geodetic_to_ned(g.lat_deg, g.lon_deg, g.alt_m)
        # the fix describes the state delay_s ago: x = 2 + (t - delay), y = 1 - 0.5 (t - delay)
        assert (e, n) == pytest.approx((2.0 + (t - delay), 1.0 - 0.5 * (t - delay)), abs=1e-6)
        assert g.alt_m == pytest.approx(488.0 + 5.0, abs=1e-6) and d == pytest.approx(-5.0)
        assert g.vel_ned_mps == pytest.approx((-0.5, 1.0, 0.0), abs=1e-9)
        assert g.time_usec == round(t * 1e6)
        assert (g.fix_type, g.satellites_visible) == (3, 10)
    # early fixes cannot look before t = 0: they describe the initial state
    n, e, _ = home.geodetic_to_ned(fixes[0][1].lat_deg, fixes[0][1].lon_deg, 0.0)
    assert fixes[0][0] < delay
    assert (e, n) == pytest.approx((2.0, 1.0), abs=1e-6)


def test_gps_at_home_is_home():
    p = at()
    g = p.sample_sensors().gps
    assert g is not None
    assert (g.lat_deg, g.lon_deg, g.alt_m) == pytest.approx((47.397742, 8.545594, 488.0))


def test_noise_has_the_configured_sigma_and_bias():
    sensors = dataclasses.replace(
        SensorParams(),
        accel_noise_mps2=0.1,
        accel_bias_mps2=(0.2, 0.0, -0.3),
        gyro_noise_radps=0.01,
    )
    ini = dataclasses.replace(Scenario().initial, position_m=(0.0, 0.0, 0.0))
    p = Plant(
        scenario=calm(initial=ini, sensors=sensors, ground=GroundParams(enabled=True)), seed=1
    )
    acc, gyr = [], []
    for _ in range(3000):
        p.step((0.0, 0.0, 0.0, 0.0), 0.001)
        imu = p.sample_sensors().imu
        acc.append(imu.accel_frd_mps2)
        gyr.append(imu.gyro_frd_radps)
    acc, gyr = np.array(acc), np.array(gyr)
    # 3000 samples: the sample std is within ~4 % (3 sigma) of the true one
    assert acc.std(axis=0) == pytest.approx([0.1] * 3, rel=0.08)
    assert gyr.std(axis=0) == pytest.approx([0.01] * 3, rel=0.08)
    assert acc.mean(axis=0) == pytest.approx([0.2, 0.0, -G - 0.3], abs=0.01)
    # ideal: exact readings
    q = Plant(scenario=p.scenario, seed=1, ideal=True)
    q.step((0.0, 0.0, 0.0, 0.0), 0.001)
    assert q.sample_sensors().imu.accel_frd_mps2 == pytest.approx((0, 0, -G), abs=1e-12)
