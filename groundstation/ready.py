"""When a launched stack is ready to fly: a heartbeat on the GCS port, then a healthy
estimator in the autopilot's zenoh status. Shared by `gs sitl` (groundstation.sitl) and
`gs demo` (groundstation.demo), which import this module and never each other.

Every wait is bounded (wall clock: it waits on processes, not on simulated time); a child
that died meanwhile fails it at once with the tail of its log.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from groundstation.link import GsError, NoVehicle, VehicleLink
from groundstation.record import TelemetrySubscriber

if TYPE_CHECKING:
    from groundstation.sitl import Sitl, SitlConfig


def wait_healthy(cfg: SitlConfig, timeout_s: float, sub: TelemetrySubscriber | None = None):
    """Until the autopilot's zenoh status says the estimator is healthy (arming possible)."""
    own = sub is None
    if own:
        try:
            sub = TelemetrySubscriber(cfg.sysid, connect=[cfg.zenoh_endpoint])
        except Exception as e:  # zenoh raises its own ZError types
            raise GsError(f"cannot open zenoh session: {e}") from None
    assert sub is not None
    try:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for _, doc in sub.query(f"quadsil/{cfg.sysid}/status", 1.0):
                if doc.get("estimator_healthy"):
                    return doc
            time.sleep(0.2)
    finally:
        if own:
            sub.close()
    raise GsError(f"estimator not healthy within {timeout_s:g} s")


def dead_error(sitl: Sitl) -> GsError | None:
    """The error for a child of the stack that exited (None: all alive)."""
    dead = sitl.dead()
    if dead is None:
        return None
    return GsError(f"{dead.name} exited with {dead.p.returncode}:\n{dead.tail()}")


def wait_ready(sitl: Sitl, timeout_s: float, link: VehicleLink | None = None) -> None:
    """A heartbeat on the GCS link (the API link when that is a serial line), then a healthy
    estimator; a dead child fails at once."""
    cfg = sitl.cfg
    own = link is None
    lk = link or VehicleLink(cfg.ready_url, cfg.sysid, timeout_s, fallback=False)
    try:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            err = dead_error(sitl)
            if err is not None:
                raise err
            if lk.recv("HEARTBEAT", 0.5) is not None:
                break
        else:
            raise NoVehicle(f"no heartbeat from the autopilot within {timeout_s:g} s")
    finally:
        if own:
            lk.close()
    wait_healthy(cfg, max(1.0, end - time.monotonic()))
