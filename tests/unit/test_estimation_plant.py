"""The "ekf" estimator on sensor streams from the real plant model (simplant.plant.Plant).

The controller flies on the plant's true state (so an estimator error cannot feed back into
the flight); the estimator only listens to the plant's HIL_SENSOR/HIL_GPS content, and its
estimate is compared with the truth. Tolerances: default sensor noise (GPS 0.3 m / 0.05 m/s at
10 Hz, baro ~8 cm) gives ~0.1 m / 0.05 m/s / 0.5 deg; the bounds leave 2-3x margin.
"""

from __future__ import annotations

import math

import pytest

from autopilot.control.registry import make_controller
from autopilot.estimation import GpsMeasurement, ImuMeasurement, make_estimator
from autopilot.estimation.params import EkfParams, EstimatorParams, OriginParams
from autopilot.trajectory import make_trajectory
from autopilot.types import VehicleState
from quadsil.frames import quat_ned_frd_from_internal
from simplant.plant import Plant

DT_S = 0.002  # 500 Hz, as the autopilot's loop


def imu_of(i) -> ImuMeasurement:
    return ImuMeasurement(
        i.time_usec,
        i.accel_frd_mps2,
        i.gyro_frd_radps,
        i.mag_frd_gauss,
        i.abs_pressure_hpa,
        i.pressure_alt_m,
        i.temperature_c,
        i.fields_updated,
    )


def gps_of(g) -> GpsMeasurement:
    return GpsMeasurement(
        g.time_usec,
        g.lat_deg,
        g.lon_deg,
        g.alt_m,
        g.vel_ned_mps,
        g.eph_m,
        g.epv_m,
        g.fix_type,
        g.satellites_visible,
    )


def fly(scenario: str, trajectory, duration_s: float, settle_s: float, seed: int = 3):
    plant = Plant.from_files(None, scenario, seed=seed)
    home = plant.scenario.home
    est = make_estimator(
        "ekf",
        EstimatorParams(
            origin=OriginParams("configured", home.lat_deg, home.lon_deg, home.alt_m),
            ekf=EkfParams(gps_delay_s=plant.scenario.sensors.gps_delay_s),
        ),
    )
    ctrl = make_controller("ft")
    traj = trajectory(plant.state)
    ep, ev, ea, invalid, speed = [], [], [], [], []
    for _ in range(round(duration_s / DT_S)):
        frame = plant.sample_sensors()
        est.on_imu(imu_of(frame.imu))
        if frame.gps is not None:
            est.on_gps(gps_of(frame.gps))
        s = plant.state
        t = plant.t_s
        if t >= settle_s:
            e = est.state()
            ep.append(math.dist(e.position_m, s.position_m))
            ev.append(math.dist(e.velocity_mps, s.velocity_mps))
            q_true = quat_ned_frd_from_internal(s.euler_rad)
            q_est = quat_ned_frd_from_internal(e.euler_rad)
            d = abs(sum(a * b for a, b in zip(q_true, q_est, strict=True)))
            ea.append(2.0 * math.acos(min(1.0, d)))
            speed.append(math.hypot(*s.velocity_mps))
            h = est.health()
            if not h.valid:
                invalid.append((t, h.reason))
        truth = VehicleState(
            s.position_m, s.velocity_mps, s.euler_rad, s.euler_rate_radps, s.body_rate_radps
        )
        out = ctrl.update(t, truth, traj.sample(t), DT_S)
        plant.step(out.u_commanded, DT_S)
    fly.max_speed_mps = max(speed)  # type: ignore[attr-defined]
    return ep, ev, ea, invalid


def rms(x) -> float:
    return math.sqrt(sum(a * a for a in x) / len(x))


def test_paper_scenario_estimate_tracks_truth():
    """The paper's scenario (disturbances, uncertainty, the descending paper trajectory from
    a free-fall start): after 3 s, the estimate is within the stated accuracy."""
    ep, ev, ea, invalid = fly("paper", lambda s: make_trajectory("paper"), 20.0, 3.0)
    assert rms(ep) < 0.2 and max(ep) < 0.4
    assert rms(ev) < 0.12 and max(ev) < 0.35
    assert rms(ea) < math.radians(1.0) and max(ea) < math.radians(2.5)
    assert not invalid


@pytest.mark.parametrize("scenario", ["hover", "gust"])
def test_takeoff_and_circle_from_the_ground(scenario):
    """Start at rest on the ground, climb to 2 m and circle (gust: wind, gusts and a 0.1 s
    GPS delay, compensated)."""

    def traj(s):
        return make_trajectory(
            "helix",
            start=VehicleState(s.position_m, s.velocity_mps, s.euler_rad),
            blend_s=3.0,
            radius_m=1.5,
            omega_radps=0.8,
            center_m=(0.0, 0.0, 2.0),
            climb_mps=0.0,
            yaw_mode="tangent",
        )

    ep, ev, ea, invalid = fly(scenario, traj, 20.0, 2.0)
    assert fly.max_speed_mps > 1.0  # type: ignore[attr-defined]  # it did fly the circle
    assert rms(ep) < 0.2 and max(ep) < 0.45
    assert rms(ev) < 0.12 and max(ev) < 0.4
    assert rms(ea) < math.radians(1.5) and max(ea) < math.radians(4.0)
    assert not invalid


@pytest.mark.parametrize("scenario", ["hover", "gust"])
def test_flies_on_its_own_estimate(scenario):
    """Estimate in the loop: take off from the ground to 2 m on the "ekf" estimate alone
    (first-fix origin, as the autopilot runs it) and hold; the true altitude stays within
    0.15 m of 2 m (gust: wind and gusts push the vehicle too) and the estimate stays valid."""
    plant = Plant.from_files(None, scenario, seed=5)
    est = make_estimator(
        "ekf", EstimatorParams(ekf=EkfParams(gps_delay_s=plant.scenario.sensors.gps_delay_s))
    )
    ctrl = make_controller("ft")
    traj, t0, hold = None, 0.0, []
    for _ in range(round(16.0 / DT_S)):
        frame = plant.sample_sensors()
        est.on_imu(imu_of(frame.imu))
        if frame.gps is not None:
            est.on_gps(gps_of(frame.gps))
        t = plant.t_s
        e = est.state()
        health = est.health()
        if traj is None:
            if not health.valid:
                plant.step((0.0, 0.0, 0.0, 0.0), DT_S)
                continue
            x, y, z = e.position_m
            traj = make_trajectory("hover", start=e, blend_s=4.0, position_m=(x, y, z + 2.0))
            t0 = t
        assert health.valid, health.reason
        out = ctrl.update(t - t0, e, traj.sample(t - t0), DT_S)
        plant.step(out.u_commanded, DT_S)
        if t - t0 > 8.0:
            hold.append(plant.state.position_m[2])
    assert len(hold) > 2000
    assert max(abs(z - 2.0) for z in hold) < 0.15
