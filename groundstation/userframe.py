"""The operator's frame, the one every gs view shows: N, E, U metres from home (X north,
Y east, Z up above home, as every command takes positions) and heading in degrees (0 north,
90 east, as MAVLink's yaw). Pure functions; the frame swaps themselves are quadsil.frames'.

The wire carries other frames: MAVLink's LOCAL_POSITION_NED is NED from the local origin (the
estimator's), the zenoh telemetry world ENU from that origin with psi = 0 facing east. Home
is HOME_POSITION's x, y, z (NED, in that same local frame); without one the views say "from
the local origin" instead of pretending.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from quadsil import frames

Vec3 = tuple[float, float, float]
FROM_HOME = "N E U from home"
FROM_ORIGIN = "N E U from the local origin"  # no home known (yet)


def neu_from_ned(p_ned: Sequence[float], home_ned: Sequence[float] | None = None) -> Vec3:
    """A local NED position (m) -> N, E, U from home (home_ned None: from the origin)."""
    h = home_ned if home_ned is not None else (0.0, 0.0, 0.0)
    return (p_ned[0] - h[0], p_ned[1] - h[1], -(p_ned[2] - h[2]))


def neu_from_enu(p_enu: Sequence[float], home_ned: Sequence[float] | None = None) -> Vec3:
    """A world ENU position (telemetry, m) -> N, E, U from home (home given in local NED)."""
    return neu_from_ned(frames.enu_to_ned(p_enu), home_ned)


def heading_deg(psi_rad: float) -> float:
    """The internal yaw psi (ENU, 0 = east, counter-clockwise) -> heading, degrees in
    [-180, 180): 0 north, 90 east, as `gs status` and MAVLink's ATTITUDE.yaw."""
    if not math.isfinite(psi_rad):
        return math.nan
    return math.degrees(frames.euler_internal_to_ned((0.0, 0.0, psi_rad))[2])
