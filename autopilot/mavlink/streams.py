"""Telemetry messages for ground stations, each built from one `Snapshot` of the vehicle.

The set is what MAVSDK's Telemetry plugin subscribes to on PX4 (docs/mavlink.md, "Streams":
each message's fields checked against PX4 SITL's, and the intended differences listed).
Optional inputs travel in `Snapshot.extra`: "imu" (the latest ImuMeasurement), "truth"
(the plant's ground-truth VehicleState, or a function giving it: decoded only when due),
"actuators" (the HIL_ACTUATOR_CONTROLS controls
sent), "thrust_frac" (commanded thrust / its limit); a message whose input is missing is
not sent.

One table, `STREAMS`, says which messages exist, their default rate (Hz, wall clock) and how
each is built; MAV_CMD_SET_MESSAGE_INTERVAL and MAV_CMD_REQUEST_MESSAGE work on that table.
Frames: the snapshot is internal (ENU/FLU); conversion to NED/FRD is done here, via
quadsil.frames, and nowhere else on this side.

Over 400 lines: one small builder per MAVLink stream (PX4's set, for MAVSDK and QGC), all
fed from the same Snapshot; the table at the end is the contract.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from autopilot.types import Reference, VehicleState
from quadsil import frames
from quadsil.frames import GeoOrigin

# MAV_SYS_STATUS_SENSOR bits
GYRO, ACCEL, MAG, BARO, GPS = 1, 2, 4, 8, 32
RATE_CTRL, ATT_CTRL, YAW_CTRL, Z_CTRL, XY_CTRL, MOTORS = 1024, 2048, 4096, 8192, 16384, 32768
AHRS = 0x200000
PREARM_CHECK = 0x10000000
SENSORS = GYRO | ACCEL | MAG | BARO | GPS
CONTROLLERS = RATE_CTRL | ATT_CTRL | YAW_CTRL | Z_CTRL | XY_CTRL | MOTORS

MSG_IDS = {
    "HEARTBEAT": 0,
    "SYS_STATUS": 1,
    "GPS_RAW_INT": 24,
    "ATTITUDE": 30,
    "ATTITUDE_QUATERNION": 31,
    "LOCAL_POSITION_NED": 32,
    "GLOBAL_POSITION_INT": 33,
    "MISSION_CURRENT": 42,
    "POSITION_TARGET_LOCAL_NED": 85,
    "AUTOPILOT_VERSION": 148,
    "EXTENDED_SYS_STATE": 245,
    "HOME_POSITION": 242,
    "NAMED_VALUE_FLOAT": 251,
    "SYSTEM_TIME": 2,
    "SCALED_PRESSURE": 29,
    "VFR_HUD": 74,
    "HIL_STATE_QUATERNION": 115,
    "HIGHRES_IMU": 105,
    "BATTERY_STATUS": 147,
    "ALTITUDE": 141,
    "ESTIMATOR_STATUS": 230,
    "ODOMETRY": 331,
    "ACTUATOR_OUTPUT_STATUS": 375,
}
MSG_NAMES = {v: k for k, v in MSG_IDS.items()}


@dataclass
class Home:
    """Home: where the vehicle was armed (PX4), in the local frame and geodetic."""

    position_m: tuple[float, float, float]  # ENU
    yaw_rad: float
    lat_deg: float
    lon_deg: float
    alt_m: float  # AMSL


@dataclass
class Snapshot:
    time_boot_ms: int
    time_usec: int
    armed: bool
    mode: str
    landed_state: int
    state: VehicleState
    estimate_ok: bool
    origin: GeoOrigin | None
    home: Home | None
    reference: Reference | None
    gps: Any = None  # the latest GpsMeasurement, or None
    mission_seq: int = 0
    mission_total: int = 0
    traj_progress: float | None = None
    sensors_ok: bool = True
    capabilities: int = 0
    extra: dict[str, Any] = field(default_factory=dict)
    # the pre-arm checks beyond the estimate's health pass (its height settled): with
    # estimate_ok, SYS_STATUS's PREARM_CHECK bit, which MAVSDK's is_armable reads
    prearm_ok: bool = True


def _global(s: Snapshot) -> tuple[float, float, float] | None:
    if s.origin is None:
        return None
    n, e, d = frames.enu_to_ned(s.state.position_m)
    return s.origin.ned_to_geodetic(n, e, d)


def sys_status(mav, s: Snapshot) -> None:
    present = SENSORS | CONTROLLERS | AHRS | PREARM_CHECK
    health = CONTROLLERS
    if s.sensors_ok:
        health |= GYRO | ACCEL | MAG | BARO
    if s.gps is not None and s.gps.fix_type >= 3:
        health |= GPS
    if s.estimate_ok:
        health |= AHRS
        if s.prearm_ok and not s.armed and s.landed_state == 1:
            health |= PREARM_CHECK
    if s.armed:
        health |= PREARM_CHECK
    # A simulated vehicle has no battery: report a healthy constant one so ground stations that
    # insist on a battery are content, and say so in the docs.
    mav.sys_status_send(present, present, health, 0, 16800, -1, 100, 0, 0, 0, 0, 0, 0)


def extended_sys_state(mav, s: Snapshot) -> None:
    mav.extended_sys_state_send(0, s.landed_state)


def local_position_ned(mav, s: Snapshot) -> None:
    n, e, d = frames.enu_to_ned(s.state.position_m)
    vn, ve, vd = frames.enu_to_ned(s.state.velocity_mps)
    mav.local_position_ned_send(s.time_boot_ms, n, e, d, vn, ve, vd)


def attitude(mav, s: Snapshot) -> None:
    r, p, y = frames.euler_internal_to_ned(s.state.euler_rad)
    wx, wy, wz = frames.flu_to_frd(s.state.body_rate_radps)
    mav.attitude_send(s.time_boot_ms, r, p, y, wx, wy, wz)


def attitude_quaternion(mav, s: Snapshot) -> None:
    q = frames.quat_ned_frd_from_internal(s.state.euler_rad)
    wx, wy, wz = frames.flu_to_frd(s.state.body_rate_radps)
    mav.attitude_quaternion_send(s.time_boot_ms, q[0], q[1], q[2], q[3], wx, wy, wz)


def global_position_int(mav, s: Snapshot) -> None:
    g = _global(s)
    if g is None:
        return
    lat, lon, alt = g
    vn, ve, vd = frames.enu_to_ned(s.state.velocity_mps)
    rel = alt - (s.home.alt_m if s.home else s.origin.alt_m)  # type: ignore[union-attr]
    hdg = round(math.degrees(frames.euler_internal_to_ned(s.state.euler_rad)[2]) % 360 * 100)
    mav.global_position_int_send(
        s.time_boot_ms,
        round(lat * 1e7),
        round(lon * 1e7),
        _i32(alt * 1000),
        _i32(rel * 1000),
        _i16(vn * 100),
        _i16(ve * 100),
        _i16(vd * 100),
        hdg % 36000,
    )


def gps_raw_int(mav, s: Snapshot) -> None:
    g = s.gps
    if g is None:
        mav.gps_raw_int_send(s.time_usec, 0, 0, 0, 0, 65535, 65535, 65535, 65535, 0)
        return
    vn, ve, _ = g.vel_ned_mps
    vel = math.hypot(vn, ve)
    cog = round(math.degrees(math.atan2(ve, vn)) % 360 * 100) if vel > 0.05 else 65535

    def cm(v: float) -> int:
        return 65535 if not math.isfinite(v) else min(65534, max(0, round(v * 100)))

    mav.gps_raw_int_send(
        g.time_usec,
        g.fix_type,
        round(g.lat_deg * 1e7),
        round(g.lon_deg * 1e7),
        round(g.alt_m * 1000),
        cm(g.eph_m),
        cm(g.epv_m),
        min(65534, round(vel * 100)),
        cog % 36000 if cog != 65535 else cog,
        g.satellites_visible,
    )


def home_position(mav, s: Snapshot) -> None:
    h = s.home
    if h is None:
        return
    n, e, d = frames.enu_to_ned(h.position_m)
    q = frames.euler_to_quat(0.0, 0.0, frames.euler_internal_to_ned((0.0, 0.0, h.yaw_rad))[2])
    mav.home_position_send(
        round(h.lat_deg * 1e7), round(h.lon_deg * 1e7), round(h.alt_m * 1000),
        n, e, d, q, 0.0, 0.0, 0.0, s.time_usec,
    )  # fmt: skip


def position_target_local_ned(mav, s: Snapshot) -> None:
    r = s.reference
    if r is None or not s.armed:
        return
    n, e, d = frames.enu_to_ned(r.position_m)
    vn, ve, vd = frames.enu_to_ned(r.velocity_mps)
    an, ae, ad = frames.enu_to_ned(r.accel_mps2)
    yaw = frames.euler_internal_to_ned((0.0, 0.0, r.yaw_rad))[2]
    mav.position_target_local_ned_send(
        s.time_boot_ms, 1, 0, n, e, d, vn, ve, vd, an, ae, ad, yaw, -r.yaw_rate_radps
    )


def mission_current(mav, s: Snapshot) -> None:
    mav.mission_current_send(s.mission_seq, s.mission_total)


def traj_progress(mav, s: Snapshot) -> None:
    if s.traj_progress is not None:
        mav.named_value_float_send(s.time_boot_ms, b"traj_prog", float(s.traj_progress))


def autopilot_version(mav, s: Snapshot) -> None:
    version = (0 << 24) | (1 << 16) | (0 << 8) | 255  # 0.1.0, FIRMWARE_VERSION_TYPE_OFFICIAL
    mav.autopilot_version_send(
        s.capabilities, version, 0, 0, 0, b"quadsil\0", b"\0" * 8, b"\0" * 8, 0, 0, 0
    )


SPEC_UNKNOWN_U16 = 65535
INT16_MAX = 32767
BATTERY_V = 16.8  # the constant healthy battery SYS_STATUS reports (4S full)
MAV_BATTERY_FUNCTION_ALL, MAV_BATTERY_TYPE_LIPO, MAV_BATTERY_CHARGE_STATE_OK = 1, 1, 1
MAV_FRAME_LOCAL_NED = 1
MAV_ESTIMATOR_TYPE_AUTOPILOT = 8
# ESTIMATOR_STATUS flags of a healthy GNSS-aided estimate (PX4 SITL reports the same 895):
# attitude, horizontal/vertical velocity, relative/absolute horizontal position, absolute
# vertical position, height above ground, predicted relative/absolute horizontal position.
ESTIMATOR_OK_FLAGS = 1 | 2 | 4 | 8 | 16 | 32 | 64 | 256 | 512


def _amsl(s: Snapshot) -> float | None:
    g = _global(s)
    return None if g is None else g[2]


def system_time(mav, s: Snapshot) -> None:
    import time

    mav.system_time_send(int(time.time() * 1e6), s.time_boot_ms)


def vfr_hud(mav, s: Snapshot) -> None:
    alt = _amsl(s)
    vn, ve, vd = frames.enu_to_ned(s.state.velocity_mps)
    hdg = math.degrees(frames.euler_internal_to_ned(s.state.euler_rad)[2]) % 360.0
    thr = s.extra.get("thrust_frac", 0.0) if s.armed else 0.0
    mav.vfr_hud_send(
        math.nan,  # no airspeed sensor (as PX4 without one)
        math.hypot(vn, ve),
        int(hdg) % 360,
        max(0, min(100, round(100.0 * thr))),
        alt if alt is not None else math.nan,
        -vd,
    )


def battery_status(mav, s: Snapshot) -> None:
    cells = [round(BATTERY_V * 1000)] + [SPEC_UNKNOWN_U16] * 9
    mav.battery_status_send(
        0, MAV_BATTERY_FUNCTION_ALL, MAV_BATTERY_TYPE_LIPO, INT16_MAX, cells,
        -1, -1, -1, 100, 0, MAV_BATTERY_CHARGE_STATE_OK, [0, 0, 0, 0], 0, 0,
    )  # fmt: skip


def altitude(mav, s: Snapshot) -> None:
    amsl = _amsl(s)
    if amsl is None:
        return
    up = s.state.position_m[2]
    rel = amsl - (s.home.alt_m if s.home else s.origin.alt_m)  # type: ignore[union-attr]
    imu = s.extra.get("imu")
    mono = imu.pressure_alt_m if imu is not None else amsl
    mav.altitude_send(s.time_usec, mono, amsl, up, rel, math.nan, math.nan)


def odometry(mav, s: Snapshot) -> None:
    n, e, d = frames.enu_to_ned(s.state.position_m)
    vn, ve, vd = frames.enu_to_ned(s.state.velocity_mps)
    q = frames.quat_ned_frd_from_internal(s.state.euler_rad)
    wx, wy, wz = frames.flu_to_frd(s.state.body_rate_radps)
    unknown = [math.nan] + [0.0] * 20  # MAVLink: NaN first = covariance unknown
    mav.odometry_send(
        s.time_usec, MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_NED, n, e, d, q, vn, ve, vd,
        wx, wy, wz, unknown, unknown, 0, MAV_ESTIMATOR_TYPE_AUTOPILOT, 0,
    )  # fmt: skip


def highres_imu(mav, s: Snapshot) -> None:
    imu = s.extra.get("imu")
    if imu is None:
        return
    a, g, m = imu.accel_frd_mps2, imu.gyro_frd_radps, imu.mag_frd_gauss
    mav.highres_imu_send(
        imu.time_usec, *a, *g, *m, imu.abs_pressure_hpa, 0.0, imu.pressure_alt_m,
        imu.temperature_c, imu.fields_updated & 0x1FFF, 0,
    )  # fmt: skip


def scaled_pressure(mav, s: Snapshot) -> None:
    imu = s.extra.get("imu")
    if imu is None:
        return
    mav.scaled_pressure_send(
        s.time_boot_ms, imu.abs_pressure_hpa, 0.0, round(imu.temperature_c * 100), 0
    )


def estimator_status(mav, s: Snapshot) -> None:
    flags = ESTIMATOR_OK_FLAGS if s.estimate_ok else 0
    g = s.gps
    eph = g.eph_m if g is not None and math.isfinite(g.eph_m) else math.nan
    epv = g.epv_m if g is not None and math.isfinite(g.epv_m) else math.nan
    mav.estimator_status_send(s.time_usec, flags, 0.0, 0.0, 0.0, 0.0, 0.0, math.nan, eph, epv)


def actuator_output_status(mav, s: Snapshot) -> None:
    act = s.extra.get("actuators")
    if act is None:
        return
    vals = [float(v) for v in act][:32]
    mav.actuator_output_status_send(s.time_usec, len(vals), vals + [0.0] * (32 - len(vals)))


def hil_state_quaternion(mav, s: Snapshot) -> None:
    """Ground truth (the plant's state, as PX4 SIH sends it), for MAVSDK's ground_truth."""
    t = s.extra.get("truth")
    if callable(t):
        t = t()
    if t is None or s.origin is None:
        return
    n, e, d = frames.enu_to_ned(t.position_m)
    lat, lon, alt = s.origin.ned_to_geodetic(n, e, d)
    vn, ve, vd = frames.enu_to_ned(t.velocity_mps)
    q = frames.quat_ned_frd_from_internal(t.euler_rad)
    wx, wy, wz = frames.flu_to_frd(t.body_rate_radps)
    mav.hil_state_quaternion_send(
        s.time_usec, q, wx, wy, wz, round(lat * 1e7), round(lon * 1e7), _i32(alt * 1000),
        _i16(vn * 100), _i16(ve * 100), _i16(vd * 100), 0, 0, 0, 0, 0,
    )  # fmt: skip


def stream_inputs(imu: Any, truth: Any, u_applied: Any, motors_on: bool) -> dict[str, Any]:
    """Snapshot.extra from the loop's latest IMU, ground truth (a state or a function) and
    applied inputs."""
    from autopilot.mavlink import plant_codec
    from quadsil import wire

    controls = plant_codec.actuator_fields(u_applied, motors_on, False)[0]
    return {
        "imu": imu,
        "truth": truth,
        "actuators": tuple(controls[:4]),
        "thrust_frac": max(0.0, float(u_applied[0]) / wire.THRUST_MAX_N) if motors_on else 0.0,
    }


def _i16(v: float) -> int:
    return max(-32768, min(32767, round(v))) if math.isfinite(v) else 0


def _i32(v: float) -> int:
    return max(-(2**31), min(2**31 - 1, round(v))) if math.isfinite(v) else 0


Builder = Callable[[Any, Snapshot], None]

# name -> (default Hz on a GCS link, builder). HEARTBEAT is sent by the endpoint itself.
STREAMS: dict[str, tuple[float, Builder]] = {
    "SYS_STATUS": (1.0, sys_status),
    "EXTENDED_SYS_STATE": (2.0, extended_sys_state),
    "LOCAL_POSITION_NED": (30.0, local_position_ned),
    "ATTITUDE": (50.0, attitude),
    "ATTITUDE_QUATERNION": (10.0, attitude_quaternion),
    "GLOBAL_POSITION_INT": (10.0, global_position_int),
    "GPS_RAW_INT": (5.0, gps_raw_int),
    "HOME_POSITION": (0.5, home_position),
    "POSITION_TARGET_LOCAL_NED": (10.0, position_target_local_ned),
    "MISSION_CURRENT": (1.0, mission_current),
    "NAMED_VALUE_FLOAT": (2.0, traj_progress),
    # What MAVSDK's Telemetry plugin asks PX4 for; PX4 SITL's own default rates are higher
    # (VFR_HUD 10, ALTITUDE 10, ODOMETRY 30, HIGHRES_IMU 50 Hz on its API link): these keep
    # the loop's budget; SET_MESSAGE_INTERVAL raises any of them.
    "SYSTEM_TIME": (1.0, system_time),
    "VFR_HUD": (4.0, vfr_hud),
    "BATTERY_STATUS": (0.5, battery_status),
    "ALTITUDE": (4.0, altitude),
    "ODOMETRY": (4.0, odometry),
    "HIGHRES_IMU": (4.0, highres_imu),
    "SCALED_PRESSURE": (1.0, scaled_pressure),
    "ESTIMATOR_STATUS": (1.0, estimator_status),
    "ACTUATOR_OUTPUT_STATUS": (2.0, actuator_output_status),
    "HIL_STATE_QUATERNION": (0.0, hil_state_quaternion),  # off until asked for, as PX4
}
# Sent only on request (MAV_CMD_REQUEST_MESSAGE).
ON_REQUEST: dict[str, Builder] = {
    "AUTOPILOT_VERSION": autopilot_version,
    **{k: v[1] for k, v in STREAMS.items()},
}
