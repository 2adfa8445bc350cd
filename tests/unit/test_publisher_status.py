"""Publisher's status topic: its payload is built only when it can go out (due, or changed),
and what goes out is what publishing it at every tick would have sent."""

from __future__ import annotations

import math
from typing import Any

from autopilot import telemetry_schema as schema
from autopilot.estimation.base import EstimatorHealth
from autopilot.flight.logic import FlightOutput
from autopilot.publisher import Publisher
from autopilot.types import Reference, VehicleState


class OnChangeSink:
    """The tap's scheduling (autopilot.telemetry.Telemetry.publish) for 'status' alone:
    queued when due on the rate grid or when the payload differs from the last queued."""

    def __init__(self, hz: float = 2.0) -> None:
        self.period = 1.0 / hz
        self.due = -math.inf
        self.last_payload: Any = None
        self.queued: list[tuple[float, dict]] = []

    def should_publish(self, topic: str, t_s: float) -> bool:
        return topic == "status" and t_s >= self.due

    def publish(self, topic: str, t_s: float, payload: dict, *, force: bool = False) -> bool:
        if topic != "status":
            return False
        if t_s >= self.due:
            self.due = t_s + self.period
        elif payload == self.last_payload:
            return False
        self.last_payload = payload
        self.queued.append((t_s, payload))
        return True

    def close(self, timeout_s: float | None = None) -> None:
        pass


def _state() -> VehicleState:
    return VehicleState()


def _ticks():
    """(t, armed, mode, healthy, home) over 4 s: arming, a mode change, home set, a fault."""
    for k in range(2000):
        t = k * 0.002
        armed = 0.5 <= t < 3.0
        mode = "AUTO.TAKEOFF" if t < 1.2 else "AUTO.LOITER"
        healthy = not (2.0 <= t < 2.1)
        home = None if t < 0.3 else (0.0, 0.0, 0.1)
        yield t, armed, mode, healthy, home


def test_status_goes_out_as_if_built_every_tick_and_is_built_only_when_it_can(monkeypatch):
    ref = Reference(position_m=(0.0, 0.0, 1.0))
    built = []
    real = schema.status_payload

    def counting(*a, **k):
        built.append(a)
        return real(*a, **k)

    fast, every = OnChangeSink(), OnChangeSink()
    pub = Publisher(fast, None, True)
    monkeypatch.setattr(schema, "status_payload", counting)
    for t, armed, mode, healthy, home in _ticks():
        out = FlightOutput(armed, ref, False, mode, 1)
        health = EstimatorHealth(healthy, "" if healthy else "gps lost")
        pub.tick(t, _state(), out, None, health, None, armed, "ekf", "ft", lambda: None, home)
        failsafe = None if healthy else "estimator: gps lost"
        every.publish("status", t, real(armed, mode, failsafe, healthy, True, home))
    assert fast.queued == every.queued
    # 8 s at 2 Hz due plus the changes; a payload per tick would be 2000
    assert len(every.queued) < 20
    assert len(built) == len(every.queued)
