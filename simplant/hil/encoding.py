"""Encoding: plant state and sensor samples -> packed MAVLink 2 frames (bytes).

The plant's outgoing messages of one exchange step (`Encoder.step_frames`): HIL_GPS when a fix
is due, HIL_STATE_QUATERNION and ODOMETRY (truth), HIL_SENSOR last. The encoders are small
functions of (state, sample) so tests can check every field; frames and units go through
`quadsil.frames` and `quadsil.wire` only. Nothing here does physics.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from quadsil import frames, hilcodec, mav, wire

Vec3 = tuple[float, float, float]

G0_MPS2 = mav.G0_MPS2  # 1 g for the mG fields of HIL_STATE_QUATERNION (standard gravity)
PLANT_SYSTEM_ID = 1
PLANT_COMPONENT_ID = mavlink.MAV_COMP_ID_USER1  # 25; receivers must not filter on it
ODOMETRY_ESTIMATOR_TYPE = mavlink.MAV_ESTIMATOR_TYPE_MOCAP  # ground truth, as a mocap would
NAN = float("nan")
UNKNOWN_COVARIANCE: tuple[float, ...] = (NAN,) + (0.0,) * 20  # MAVLink: NaN first = unknown
UINT16_UNKNOWN = 65535


def _i(x: float, lo: int, hi: int, unknown: int = 0) -> int:
    """Round to an integer field's range; NaN (a diverged plant) becomes `unknown`."""
    if x != x:
        return unknown
    if x <= lo:
        return lo
    if x >= hi:
        return hi
    return round(x)


# `_i` with the range written in: one call per field instead of two (a dozen per step).
def _i32(x: float) -> int:
    if x != x:
        return 0
    return -2147483648 if x <= -2147483648 else 2147483647 if x >= 2147483647 else round(x)


def _i16(x: float) -> int:
    if x != x:
        return 0
    return -32768 if x <= -32768 else 32767 if x >= 32767 else round(x)


def _u16(x: float) -> int:
    if x != x:
        return UINT16_UNKNOWN
    return 0 if x <= 0 else 65534 if x >= 65534 else round(x)


# Not frozen: this record is built every step, and a frozen dataclass's __init__ costs a call
# per field (~10x a plain one). Treat it as read-only (dataclasses.replace for a changed copy).
@dataclass(slots=True)
class Truth:
    """Ground truth of one step in MAVLink's frames, SI floats (before integer scaling)."""

    q_ned_frd: tuple[float, float, float, float]  # (w, x, y, z), body FRD -> world NED
    rate_frd_radps: Vec3  # body FRD angular velocity
    position_ned_m: Vec3  # from the plant origin (home)
    velocity_ned_mps: Vec3
    velocity_frd_mps: Vec3  # the same velocity in body FRD (ODOMETRY's child frame)
    specific_force_frd_mps2: Vec3  # what an ideal accelerometer reads (hover: z = -g)
    lat_deg: float
    lon_deg: float
    alt_m: float  # AMSL


def truth_from_state(state: Any, home: frames.GeoOrigin, gravity_mps2: float) -> Truth:
    """PlantState (world ENU, body FLU, ZYX Euler) -> the truth fields, MAVLink frames."""
    eta = state.euler_rad
    r = frames.rotmat_of_euler(eta)  # rows: body FLU -> world ENU (the sensors' too: memo)
    v_enu = state.velocity_mps
    a = state.accel_mps2
    f_enu = (a[0], a[1], a[2] + gravity_mps2)  # specific force = a - g, g = -g e3 in ENU
    v_flu = _rt_mul(r, v_enu)
    f_flu = _rt_mul(r, f_enu)
    ned = frames.enu_to_ned(state.position_m)
    lat, lon, alt = home.ned_to_geodetic(*ned)
    return Truth(
        q_ned_frd=frames.quat_ned_frd_from_internal(eta),
        rate_frd_radps=frames.flu_to_frd(state.body_rate_radps),
        position_ned_m=ned,
        velocity_ned_mps=frames.enu_to_ned(v_enu),
        velocity_frd_mps=frames.flu_to_frd(v_flu),
        specific_force_frd_mps2=frames.flu_to_frd(f_flu),
        lat_deg=lat,
        lon_deg=lon,
        alt_m=alt,
    )


def _rt_mul(r: tuple[Vec3, Vec3, Vec3], v: Sequence[float]) -> Vec3:
    """R^T v for R given as rows (world -> body when R is body -> world)."""
    return (
        r[0][0] * v[0] + r[1][0] * v[1] + r[2][0] * v[2],
        r[0][1] * v[0] + r[1][1] * v[1] + r[2][1] * v[2],
        r[0][2] * v[0] + r[1][2] * v[1] + r[2][2] * v[2],
    )


class Encoder:
    """Packs the plant's outgoing messages. Owns the MAVLink sequence number (one per frame).

    Frames are packed by `quadsil.hilcodec` (byte-identical to pymavlink, several times
    faster); with signing on (`signing` set, see `quadsil.signing.apply`) pymavlink packs and
    signs them. Each encoder takes its message's values in the wire (size-sorted) order.
    """

    def __init__(
        self,
        system_id: int = PLANT_SYSTEM_ID,
        component_id: int = PLANT_COMPONENT_ID,
        estimator_type: int = ODOMETRY_ESTIMATOR_TYPE,
    ) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.estimator_type = estimator_type
        self.reset_counter = 0  # ODOMETRY.reset_counter: bumped on every plant (re)start

    def _pack(self, codec: hilcodec.MessageCodec, *wire_values: Any) -> bytes:
        mav = self.mav
        if mav.signing.sign_outgoing:
            buf = bytes(codec.cls(*codec.fields_from_wire(wire_values)).pack(mav))
        else:
            buf = codec.pack(mav.seq, mav.srcSystem, mav.srcComponent, *wire_values)
        mav.seq = (mav.seq + 1) & 0xFF
        return buf

    def hil_sensor(self, time_usec: int, imu: Any, reset: bool = False) -> bytes:
        """HIL_SENSOR from an ImuSample: SI units, body FRD; the reset bit if `reset`."""
        flags = int(imu.fields_updated) & 0xFFFFFFFF  # the plant may set the reset bit too
        if reset:
            flags |= wire.HIL_SENSOR_RESET
        return self._pack(
            hilcodec.HIL_SENSOR,
            time_usec,
            *imu.accel_frd_mps2,
            *imu.gyro_frd_radps,
            *imu.mag_frd_gauss,
            imu.abs_pressure_hpa,
            imu.diff_pressure_hpa,
            imu.pressure_alt_m,
            imu.temperature_c,
            flags,
            0,  # id
        )

    def hil_gps(self, time_usec: int, gps: Any) -> bytes:
        """HIL_GPS from a GpsSample: degE7, mm AMSL, cm, cm/s NED, cdeg."""
        vn, ve, vd = gps.vel_ned_mps
        speed = math.hypot(vn, ve)
        cog = math.degrees(math.atan2(ve, vn)) % 360.0 if speed > 0.0 else NAN
        return self._pack(
            hilcodec.HIL_GPS,
            time_usec,
            _i32(gps.lat_deg * 1e7),
            _i32(gps.lon_deg * 1e7),
            _i32(gps.alt_m * 1000.0),
            _u16(gps.eph_m * 100.0),
            _u16(gps.epv_m * 100.0),
            _u16(speed * 100.0),
            _i16(vn * 100.0),
            _i16(ve * 100.0),
            _i16(vd * 100.0),
            _i(cog * 100.0, 0, 35999, UINT16_UNKNOWN),
            _i(gps.fix_type, 0, 255),
            _i(gps.satellites_visible, 0, 254, 255),
            0,  # id
            0,  # yaw: not available
        )

    def hil_state_quaternion(self, time_usec: int, t: Truth) -> bytes:
        """HIL_STATE_QUATERNION: truth, q NED->FRD, FRD rates, degE7/mm, NED cm/s, FRD mG."""
        vn, ve, vd = t.velocity_ned_mps
        speed_cmps = _u16(math.sqrt(vn * vn + ve * ve + vd * vd) * 100.0)
        fx, fy, fz = t.specific_force_frd_mps2
        k = 1000.0 / G0_MPS2
        return self._pack(
            hilcodec.HIL_STATE_QUATERNION,
            time_usec,
            *t.q_ned_frd,
            *t.rate_frd_radps,
            _i32(t.lat_deg * 1e7),
            _i32(t.lon_deg * 1e7),
            _i32(t.alt_m * 1000.0),
            _i16(vn * 100.0),
            _i16(ve * 100.0),
            _i16(vd * 100.0),
            speed_cmps,  # no wind on the wire: airspeed = ground speed
            speed_cmps,
            _i16(fx * k),
            _i16(fy * k),
            _i16(fz * k),
        )

    def odometry(self, time_usec: int, t: Truth) -> bytes:
        """ODOMETRY: truth as full floats, LOCAL_NED position, BODY_FRD velocity and rates."""
        return self._pack(
            hilcodec.ODOMETRY,
            time_usec,
            *t.position_ned_m,
            *t.q_ned_frd,
            *t.velocity_frd_mps,
            *t.rate_frd_radps,
            *UNKNOWN_COVARIANCE,
            *UNKNOWN_COVARIANCE,
            mavlink.MAV_FRAME_LOCAL_NED,
            mavlink.MAV_FRAME_BODY_FRD,
            self.reset_counter & 0xFF,
            self.estimator_type,
            100,  # quality: truth is the best there is
        )

    def step_frames(
        self,
        time_usec: int,
        state: Any,
        sensors: Any,
        home: frames.GeoOrigin,
        gravity_mps2: float,
        reset: bool = False,
    ) -> list[bytes]:
        """All datagrams of one exchange step, in wire order (HIL_SENSOR last)."""
        out = []
        gps = getattr(sensors, "gps", None)
        if gps is not None:
            out.append(self.hil_gps(time_usec, gps))
        truth = truth_from_state(state, home, gravity_mps2)
        out.append(self.hil_state_quaternion(time_usec, truth))
        out.append(self.odometry(time_usec, truth))
        out.append(self.hil_sensor(time_usec, sensors.imu, reset))
        return out
