"""The streams MAVSDK's Telemetry plugin subscribes to on PX4, as quadsil builds them: each
packed and parsed by pymavlink (a wrong type or count fails), each field checked against the
snapshot it came from, in PX4's units and frames (docs/mavlink.md, "Streams")."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from autopilot.estimation.measurements import ImuMeasurement
from autopilot.mavlink import streams
from autopilot.types import VehicleState
from quadsil import atmosphere
from quadsil.frames import GeoOrigin

HOME = streams.Home((0, 0, 0), 0.0, 47.397742, 8.545594, 488.0)
ALT_AMSL = 488.0 + 3.0
IMU = ImuMeasurement(
    time_usec=5_000_000, accel_frd_mps2=(0.1, -0.2, -9.8), gyro_frd_radps=(0.01, 0.02, -0.03),
    mag_frd_gauss=(0.2, 0.0, 0.4), abs_pressure_hpa=atmosphere.pressure_hpa_from_alt_m(ALT_AMSL),
    pressure_alt_m=ALT_AMSL, temperature_c=15.0, fields_updated=0x1FFF,
)  # fmt: skip
STATE = VehicleState(
    position_m=(1.0, 2.0, 3.0), velocity_mps=(0.3, 0.4, -0.5), euler_rad=(0.0, 0.0, 0.0)
)


def _snap(**extra) -> streams.Snapshot:
    return streams.Snapshot(
        time_boot_ms=5000, time_usec=5_000_000, armed=True, mode="AUTO.LOITER", landed_state=2,
        state=STATE, estimate_ok=True, origin=GeoOrigin(47.397742, 8.545594, 488.0), home=HOME,
        reference=None, extra=extra,
    )  # fmt: skip


class _Capture:
    def __init__(self) -> None:
        self.msgs: list = []
        self.rx = mavlink2.MAVLink(None)

    def write(self, data: bytes) -> None:
        self.msgs += self.rx.parse_buffer(data) or []


def build(name: str, snap: streams.Snapshot):
    cap = _Capture()
    streams.STREAMS[name][1](mavlink2.MAVLink(cap, srcSystem=1, srcComponent=1), snap)
    assert len(cap.msgs) <= 1
    return cap.msgs[0] if cap.msgs else None


def test_every_stream_has_its_message_id() -> None:
    for name in streams.STREAMS:
        assert getattr(mavlink2, f"MAVLINK_MSG_ID_{name}") == streams.MSG_IDS[name]


def test_vfr_hud_altitude_odometry_in_px4_units() -> None:
    s = _snap(thrust_frac=0.48)
    hud = build("VFR_HUD", s)
    # ENU velocity (0.3, 0.4, -0.5): ground speed 0.5 m/s, descending at 0.5 m/s; yaw 0 ENU
    # (facing east) is heading 90 deg
    assert hud.groundspeed == pytest.approx(0.5)
    assert hud.climb == pytest.approx(-0.5)
    assert hud.heading == 90 and hud.throttle == 48
    assert hud.alt == pytest.approx(ALT_AMSL, abs=0.01) and math.isnan(hud.airspeed)
    alt = build("ALTITUDE", _snap(imu=IMU))
    assert alt.altitude_amsl == pytest.approx(ALT_AMSL, abs=0.01)
    assert alt.altitude_relative == pytest.approx(3.0, abs=0.01)
    assert alt.altitude_local == pytest.approx(3.0)
    assert alt.altitude_monotonic == pytest.approx(ALT_AMSL)
    od = build("ODOMETRY", s)
    assert (od.frame_id, od.child_frame_id) == (1, 1)  # both MAV_FRAME_LOCAL_NED, as PX4
    assert (od.x, od.y, od.z) == pytest.approx((2.0, 1.0, -3.0))
    assert (od.vx, od.vy, od.vz) == pytest.approx((0.4, 0.3, 0.5))
    assert math.isnan(od.pose_covariance[0])  # unknown


def test_imu_pressure_and_time() -> None:
    imu = build("HIGHRES_IMU", _snap(imu=IMU))
    assert (imu.xacc, imu.yacc, imu.zacc) == pytest.approx(IMU.accel_frd_mps2)
    assert imu.abs_pressure == pytest.approx(IMU.abs_pressure_hpa)  # hPa, as the spec says
    assert build("HIGHRES_IMU", _snap()) is None  # no IMU yet: nothing, not zeros
    p = build("SCALED_PRESSURE", _snap(imu=IMU))
    assert p.press_abs == pytest.approx(IMU.abs_pressure_hpa) and p.temperature == 1500
    t = build("SYSTEM_TIME", _snap())
    assert t.time_boot_ms == 5000 and t.time_unix_usec > 1.6e15  # after 2020


def test_battery_estimator_actuators_truth() -> None:
    b = build("BATTERY_STATUS", _snap())
    assert b.voltages[0] == 16800 and b.battery_remaining == 100 and b.voltages[1] == 65535
    e = build("ESTIMATOR_STATUS", _snap())
    assert e.flags == 895  # what PX4 SITL reports when healthy
    a = build("ACTUATOR_OUTPUT_STATUS", _snap(actuators=(0.5, 0.6, 0.5, 0.6)))
    assert a.active == 4 and a.actuator[:5] == pytest.approx([0.5, 0.6, 0.5, 0.6, 0.0])
    truth = VehicleState(position_m=(10.0, 0.0, 5.0))
    h = build("HIL_STATE_QUATERNION", _snap(truth=truth))
    back = GeoOrigin(47.397742, 8.545594, 488.0).geodetic_to_ned(
        h.lat * 1e-7, h.lon * 1e-7, h.alt * 1e-3
    )
    assert back == pytest.approx((0.0, 10.0, -5.0), abs=0.02)  # 10 m east, 5 m up
    assert streams.STREAMS["HIL_STATE_QUATERNION"][0] == 0.0  # off until asked for
