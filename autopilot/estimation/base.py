"""The one estimator interface, its health report, and the shared frame helpers.

Estimators take MAVLink-frame measurements (`measurements.py`) and report
`autopilot.types.VehicleState` in the internal frame (world ENU relative to the local origin,
body FLU, ZYX Euler). Every frame change goes through `quadsil.frames`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

from autopilot.estimation.measurements import (
    GpsMeasurement,
    ImuMeasurement,
    OdometryMeasurement,
    StateQuaternionMeasurement,
)
from autopilot.types import VehicleState
from quadsil.frames import (
    GeoOrigin,
    Vec3,
    frd_to_flu,
    internal_from_quat_ned_frd,
    ned_to_enu,
)


@dataclass(frozen=True, slots=True)
class EstimatorHealth:
    """Whether the estimate may be flown on. `valid` false always comes with a `reason`.

    Standard deviations are 1-sigma, the largest over the axes. Innovation test ratios follow
    PX4: innovation^2 / (gate^2 * innovation variance), > 1 means rejected.
    """

    valid: bool
    reason: str = ""
    position_std_m: float = math.nan
    velocity_std_mps: float = math.nan
    attitude_std_rad: float = math.nan
    test_ratios: dict[str, float] = field(default_factory=dict)
    counters: dict[str, int] = field(default_factory=dict)
    time_usec: int = 0  # latest measurement time seen


class Estimator(Protocol):
    """Every `on_*` returns quickly and ignores what the estimator does not use."""

    name: str

    @property
    def consumes(self) -> frozenset[int]:
        """Plant message ids it needs decoded beyond HIL_SENSOR and HIL_GPS."""
        ...

    @property
    def origin(self) -> GeoOrigin | None: ...

    def reset(self) -> None: ...

    def on_imu(self, m: ImuMeasurement) -> None: ...

    def on_gps(self, m: GpsMeasurement) -> None: ...

    def on_state_quaternion(self, m: StateQuaternionMeasurement) -> None: ...

    def on_odometry(self, m: OdometryMeasurement) -> None: ...

    def state(self) -> VehicleState: ...

    def health(self, now_usec: int | None = None) -> EstimatorHealth: ...


def euler_rate_from_body_rate(euler_rad: Sequence[float], body_rate_flu: Sequence[float]) -> Vec3:
    """eta_dot = W(eta) omega for ZYX Euler angles (phi, theta, psi) and body FLU rate (rad/s).

    W is singular at theta = +-90 deg; cos(theta) is floored there (the attitude is then
    meaningless for the paper's controller anyway).
    """
    phi, theta = float(euler_rad[0]), float(euler_rad[1])
    p, q, r = map(float, body_rate_flu)
    sf, cf = math.sin(phi), math.cos(phi)
    ct = math.cos(theta)
    if abs(ct) < 1e-6:
        ct = math.copysign(1e-6, ct)
    tt = math.sin(theta) / ct
    return (p + (q * sf + r * cf) * tt, q * cf - r * sf, (q * sf + r * cf) / ct)


def vehicle_state_from_ned(
    position_ned_m: Sequence[float],
    velocity_ned_mps: Sequence[float],
    q_ned_frd: Sequence[float],
    body_rate_frd_radps: Sequence[float],
) -> VehicleState:
    """MAVLink-frame estimate -> internal VehicleState (ENU/FLU, ZYX Euler, eta_dot)."""
    euler = internal_from_quat_ned_frd(q_ned_frd)
    rate_flu = frd_to_flu(body_rate_frd_radps)
    return VehicleState(
        position_m=ned_to_enu(position_ned_m),
        velocity_mps=ned_to_enu(velocity_ned_mps),
        euler_rad=euler,
        euler_rate_radps=euler_rate_from_body_rate(euler, rate_flu),
        body_rate_radps=rate_flu,
    )


def gps_fix_usable(m: GpsMeasurement) -> bool:
    """A 3D fix with finite numbers (eph/epv may be NaN = unknown)."""
    return (
        m.fix_type >= 3
        and math.isfinite(m.lat_deg)
        and math.isfinite(m.lon_deg)
        and math.isfinite(m.alt_m)
        and abs(m.lat_deg) <= 90.0
        and abs(m.lon_deg) <= 180.0
    )
