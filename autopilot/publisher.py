"""The autopilot's zenoh topics, published after each control tick (never before the send),
and the ground truth they carry for comparison.

`Publisher.tick` builds only the payloads that are due (`TelemetrySink.should_publish`), so a
disabled tap (NullTelemetry) costs the loop one call per topic. The truth is a "truth"
estimator fed HIL_STATE_QUATERNION, built once the flight estimator has fixed its local origin
and with that same origin, so estimate and truth compare in one frame.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from autopilot import telemetry_schema as schema
from autopilot.estimation.base import EstimatorHealth
from autopilot.flight.logic import FlightOutput
from autopilot.interfaces import Estimator, PlantLink, TelemetrySink, Timing
from autopilot.mavlink import plant_codec
from autopilot.types import ControlOutput, VehicleState
from quadsil.mav import MSG_HIL_STATE_QUATERNION


@dataclass
class Truth:
    """Ground truth for telemetry only (never flown on)."""

    factory: Callable[[Any], Estimator] | None
    estimator: Estimator | None = None
    seen: bool = False

    def reset(self) -> None:
        self.estimator, self.seen = None, False

    def on_state_quaternion(self, m: Any, origin: Any) -> None:
        if self.estimator is None and self.factory is not None and origin is not None:
            self.estimator = self.factory(origin)
        if self.estimator is not None:
            self.estimator.on_state_quaternion(m)
            self.seen = True

    def state(self, plant: PlantLink, origin: Any) -> VehicleState | None:
        # When the flight estimator does not use HIL_STATE_QUATERNION the link skips decoding
        # it each step; decode the latest one only now, at the telemetry rate.
        msg = plant.decode_latest(MSG_HIL_STATE_QUATERNION)
        if msg is not None:
            self.on_state_quaternion(plant_codec.state_from_hil_state_quaternion(msg), origin)
        return self.estimator.state() if self.estimator is not None and self.seen else None


@dataclass
class Publisher:
    telemetry: TelemetrySink
    timing: Timing | None
    lockstep: bool
    _status_key: tuple | None = field(default=None, init=False)  # last status built

    def tick(
        self,
        t: float,
        state: VehicleState,
        out: FlightOutput,
        co: ControlOutput | None,
        health: EstimatorHealth,
        failsafe: str | None,
        armed: bool,
        estimator_name: str,
        controller_name: str,
        truth: Callable[[], VehicleState | None],
        home_m: tuple[float, float, float] | None = None,
    ) -> None:
        tm = self.telemetry
        if tm.should_publish("state", t):
            tm.publish("state", t, schema.state_payload(state, truth(), estimator_name))
        if tm.should_publish("reference", t):
            tm.publish("reference", t, schema.reference_payload(out.reference, out.mode))
        if co is not None:
            if tm.should_publish("control", t):
                tm.publish("control", t, schema.control_payload(co, controller_name))
            if tm.should_publish("observer", t):
                tm.publish("observer", t, schema.observer_payload(co, controller_name))
        if self.timing is not None and tm.should_publish("timing", t):
            tm.publish("timing", t, self.timing.payload())
        failsafe = failsafe or (None if health.valid else f"estimator: {health.reason}")
        # status goes out when due or when it changed (an on_change topic): the same inputs
        # as last tick's and not due is a publish() that would return False, so skip
        # building its payload (every tick otherwise).
        key = (armed, out.mode, failsafe, health.valid, None if home_m is None else tuple(home_m))
        if key == self._status_key and not tm.should_publish("status", t):
            return
        self._status_key = key
        payload = schema.status_payload(
            armed, out.mode, failsafe, health.valid, self.lockstep, home_m
        )
        tm.publish("status", t, payload)
