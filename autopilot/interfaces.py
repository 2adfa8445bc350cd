"""The collaborators the autopilot loop (autopilot/loop.py) is built from, as Protocols: every
hook the loop calls is declared here or in the part's own module, never looked up by name.

- `Estimator`: autopilot/estimation/base.py; `Controller`: autopilot/control/base.py.
- `PlantLink`: the HIL link (autopilot.mavlink.udp_server.UdpServerLink, or
  autopilot.mavlink.link.Link for serial/TCP).
- `TelemetrySink`: autopilot.telemetry.Telemetry / NullTelemetry (zenoh).
- `Timing`: autopilot.timing.LoopTiming.
"""

from __future__ import annotations

from typing import Any, Protocol

from autopilot.control.base import Controller
from autopilot.estimation.base import Estimator

__all__ = ["Controller", "Estimator", "PlantLink", "TelemetrySink", "Timing"]


class PlantLink(Protocol):
    name: str
    mav: Any  # pymavlink MAVLink object: the slow path and signing
    wanted: set[int] | None  # message ids to decode (None: all)
    fast: dict[int, Any] | None  # message ids decoded by quadsil.hilcodec

    def fileno(self) -> int: ...

    def recv_all(self, limit: int = 256) -> list: ...

    def send_fast(self, codec: Any, *wire_values: Any) -> None: ...

    def decode_latest(self, msgid: int) -> Any | None: ...

    def close(self) -> None: ...


class TelemetrySink(Protocol):
    def should_publish(self, topic: str, t_s: float) -> bool: ...

    def publish(
        self, topic: str, t_s: float, payload: dict[str, Any], *, force: bool = False
    ) -> bool: ...

    def close(self, timeout_s: float | None = None) -> None: ...


class Timing(Protocol):
    stats: dict[str, Any]

    def add(self, figure: str, value_us: float) -> None: ...

    def tick(self, start_s: float) -> float: ...

    def payload(self) -> dict[str, object]: ...

    def report(self) -> dict[str, object]: ...
