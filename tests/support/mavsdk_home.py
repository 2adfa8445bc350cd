"""MAVSDK's home, once MAVSDK has one.

`Telemetry.home()` is NaN until MAVSDK has received HOME_POSITION (quadsil, as PX4, streams
it at 0.5 Hz once the first valid position has set home). The other Telemetry subscriptions
can all deliver before that: a mission planned around a NaN home has NaN waypoints, which
MAVSDK's mission plugin leaves out of the upload (MAVSDK's mission example waits for
`health.is_home_position_ok` first, for that reason).
"""

from __future__ import annotations

import math

from tests.support.procs import wait_for


def known_home(tel, timeout_s: float = 40.0):
    """tel: a MAVSDK Telemetry. Its home() once finite (TimeoutError after timeout_s)."""

    def ok():
        if not tel.health().is_home_position_ok:
            return None
        h = tel.home()
        finite = all(math.isfinite(v) for v in (h.latitude_deg, h.longitude_deg))
        return h if finite else None

    return wait_for(ok, timeout_s, "MAVSDK: a home position (HOME_POSITION)", poll=0.1)
