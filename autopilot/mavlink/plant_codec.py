"""Plant messages <-> the estimator's measurement types and the actuator message.

Scaling only (degE7 -> deg, mm -> m, cm/s -> m/s, mG -> m/s^2); frames stay MAVLink's
(NED/FRD). The wire contract is docs/wire-contract.md.
"""

from __future__ import annotations

import math

from autopilot.estimation.measurements import (
    GpsMeasurement,
    ImuMeasurement,
    OdometryMeasurement,
    StateQuaternionMeasurement,
)
from quadsil import wire
from quadsil.mav import G0_MPS2

G0 = G0_MPS2  # mG -> m/s^2 uses standard gravity
UINT16_MAX = 65535


def imu_from_hil_sensor(m) -> ImuMeasurement:
    return ImuMeasurement(
        time_usec=int(m.time_usec),
        accel_frd_mps2=(m.xacc, m.yacc, m.zacc),
        gyro_frd_radps=(m.xgyro, m.ygyro, m.zgyro),
        mag_frd_gauss=(m.xmag, m.ymag, m.zmag),
        abs_pressure_hpa=m.abs_pressure,
        pressure_alt_m=m.pressure_alt,
        temperature_c=m.temperature,
        fields_updated=int(m.fields_updated),
    )


def gps_from_hil_gps(m) -> GpsMeasurement:
    def acc(v: int) -> float:
        return math.nan if v == UINT16_MAX else v / 100.0

    return GpsMeasurement(
        time_usec=int(m.time_usec),
        lat_deg=m.lat * 1e-7,
        lon_deg=m.lon * 1e-7,
        alt_m=m.alt * 1e-3,
        vel_ned_mps=(m.vn / 100.0, m.ve / 100.0, m.vd / 100.0),
        eph_m=acc(m.eph),
        epv_m=acc(m.epv),
        fix_type=int(m.fix_type),
        satellites_visible=int(m.satellites_visible),
    )


def state_from_hil_state_quaternion(m) -> StateQuaternionMeasurement:
    return StateQuaternionMeasurement(
        time_usec=int(m.time_usec),
        q_ned_frd=tuple(m.attitude_quaternion),  # type: ignore[arg-type]
        body_rate_frd_radps=(m.rollspeed, m.pitchspeed, m.yawspeed),
        lat_deg=m.lat * 1e-7,
        lon_deg=m.lon * 1e-7,
        alt_m=m.alt * 1e-3,
        vel_ned_mps=(m.vx / 100.0, m.vy / 100.0, m.vz / 100.0),
        accel_frd_mps2=(m.xacc * 1e-3 * G0, m.yacc * 1e-3 * G0, m.zacc * 1e-3 * G0),
    )


def odometry_from_msg(m) -> OdometryMeasurement:
    return OdometryMeasurement(
        time_usec=int(m.time_usec),
        position_ned_m=(m.x, m.y, m.z),
        q_ned_frd=tuple(m.q),  # type: ignore[arg-type]
        velocity_frd_mps=(m.vx, m.vy, m.vz),
        body_rate_frd_radps=(m.rollspeed, m.pitchspeed, m.yawspeed),
    )


def actuator_fields(
    u_applied,
    armed: bool,
    lockstep: bool,
    thrust_full_n: float = wire.THRUST_MAX_N,
    moment_full: float = wire.MOMENT_MAX,
) -> tuple[list[float], int, int]:
    """(controls[16], mode, flags) of HIL_ACTUATOR_CONTROLS for the applied inputs, normalised
    by the full scale (the autopilot's limits.thrust_max_n / moment_max)."""
    controls = (
        wire.controls_from_inputs(u_applied, thrust_full_n, moment_full) if armed else [0.0] * 16
    )
    mode = wire.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
    flags = wire.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP if lockstep else 0
    return controls, mode, flags


def motor_fields(commands, armed: bool, lockstep: bool) -> tuple[list[float], int, int]:
    """(controls[16], mode, flags) of HIL_ACTUATOR_CONTROLS carrying four motor commands in
    [0, 1] (`--mixer`: controls[0..3] = motors 1..4 in PX4's quad-x order, as PX4 sends them);
    all zero when disarmed or `commands` is None."""
    controls = [0.0] * 16
    if armed and commands is not None:
        controls[:4] = [float(c) for c in commands]
    mode = wire.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
    flags = wire.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP if lockstep else 0
    return controls, mode, flags


def full_scale_announcement(thrust_full_n: float, moment_full: float) -> list[tuple[bytes, float]]:
    """(name, value) of the NAMED_VALUE_FLOATs that tell the plant our full scale
    (quadsil.wire.FULL_THRUST_NAME / FULL_MOMENT_NAME); a foreign plant ignores them."""
    return [
        (wire.FULL_THRUST_NAME.encode(), float(thrust_full_n)),
        (wire.FULL_MOMENT_NAME.encode(), float(moment_full)),
    ]


def full_scale_of(controller) -> tuple[float, float]:
    """(full thrust N, full moment) the autopilot normalises by: its controller's limits."""
    lim = controller.params.limits
    return float(lim.thrust_max_n), float(lim.moment_max)


def send_full_scale(mav, time_boot_ms: int, thrust_full_n: float, moment_full: float) -> None:
    """The full-scale announcement on the plant link (docs/wire-contract.md, "Full scale")."""
    for name, value in full_scale_announcement(thrust_full_n, moment_full):
        mav.named_value_float_send(int(time_boot_ms) & 0xFFFFFFFF, name, value)
