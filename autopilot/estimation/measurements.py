"""Sensor measurements as the plant link hands them to the estimators.

MAVLink frames (world NED, body FRD) and SI units, exactly as on the wire after scaling; no
pymavlink objects. The plant link decodes one message into one of these; estimators convert to
the internal frame (ENU/FLU) through `quadsil.frames` only.
"""

from __future__ import annotations

from dataclasses import dataclass

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


# Not frozen: built every control step, and a frozen dataclass's __init__ costs a call per
# field (~10x a plain one). Treat it as read-only (dataclasses.replace for a changed copy).
@dataclass(slots=True)
class ImuMeasurement:
    """HIL_SENSOR. `fields_updated` carries the HIL_SENSOR_UPDATED_FLAGS bits
    (`quadsil.wire.HIL_SENSOR_*`); a field whose bit is clear is stale and is not fused."""

    time_usec: int
    accel_frd_mps2: Vec3  # specific force, body FRD (hover: (0, 0, -9.81))
    gyro_frd_radps: Vec3  # body FRD angular velocity
    mag_frd_gauss: Vec3  # magnetic field, body FRD
    abs_pressure_hpa: float
    pressure_alt_m: float  # altitude AMSL the plant derived from the pressure (ISA)
    temperature_c: float
    fields_updated: int


@dataclass(frozen=True, slots=True)
class GpsMeasurement:
    """HIL_GPS, integers already scaled: degrees, m AMSL, m/s NED, m (eph/epv as 1-sigma-ish
    accuracies; NaN when the sender gives UINT16_MAX 'unknown')."""

    time_usec: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    vel_ned_mps: Vec3
    eph_m: float
    epv_m: float
    fix_type: int  # GPS_FIX_TYPE: >= 3 is a 3D fix
    satellites_visible: int


@dataclass(frozen=True, slots=True)
class StateQuaternionMeasurement:
    """HIL_STATE_QUATERNION (ground truth), scaled to SI: degE7 -> deg, mm -> m, cm/s -> m/s,
    mG -> m/s^2."""

    time_usec: int
    q_ned_frd: Quat  # (w, x, y, z), body FRD -> world NED
    body_rate_frd_radps: Vec3
    lat_deg: float
    lon_deg: float
    alt_m: float
    vel_ned_mps: Vec3
    accel_frd_mps2: Vec3


@dataclass(frozen=True, slots=True)
class OdometryMeasurement:
    """ODOMETRY with frame_id MAV_FRAME_LOCAL_NED and child_frame_id MAV_FRAME_BODY_FRD."""

    time_usec: int
    position_ned_m: Vec3  # local NED, already relative to the local origin
    q_ned_frd: Quat
    velocity_frd_mps: Vec3  # in the child frame, body FRD
    body_rate_frd_radps: Vec3
