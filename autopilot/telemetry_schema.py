"""The zenoh telemetry schema in one place: envelope, per-topic fields, payload builders.

Every sample on `quadsil/<sysid>/<topic>` is one JSON object (UTF-8, `application/json`):

    {"schema": 1, "sysid": 1, "topic": "state", "seq": 42, "t_s": 12.34, ...topic fields}

`t_s` is the autopilot clock (simulation time in lockstep, the monotonic clock since start in
real time), `seq` counts publish() calls per topic (a gap = samples dropped by the tap's
queue or the network). Frames are the internal ones: world ENU (x east, y north, z up),
body FLU, Euler ZYX (phi, theta, psi) of R_b^e. Non-finite numbers are sent as null.

The builders below turn the flight loop's typed hand-offs into payload dicts; the loop calls
them only when `Telemetry.should_publish(topic, t_s)` says the sample will go out. They copy
tuples by reference (no per-element work): JSON turns tuples into arrays.

`TOPIC_FIELDS` documents each topic's top-level fields (name -> (type, unit/frame, meaning));
docs/telemetry.md is written from it and a test checks every builder against it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from autopilot.types import ControlOutput, Reference, VehicleState

SCHEMA_VERSION = 1
ENVELOPE_FIELDS: dict[str, tuple[str, str, str]] = {
    "schema": ("int", "", f"schema version, {SCHEMA_VERSION}"),
    "sysid": ("int", "", "MAVLink system id of the autopilot"),
    "topic": ("str", "", "the last segment of the key expression"),
    "seq": ("int", "", "per-topic counter of samples handed to the tap, from 1"),
    "t_s": ("float", "s", "autopilot clock (simulation time in lockstep)"),
}

STATE_FIELDS: dict[str, tuple[str, str, str]] = {
    "position_m": ("float[3]", "m, world ENU", "position"),
    "velocity_mps": ("float[3]", "m/s, world ENU", "velocity"),
    "euler_rad": ("float[3]", "rad, ZYX of R_b^e", "(phi roll, theta pitch, psi yaw)"),
    "euler_rate_radps": ("float[3]", "rad/s", "Euler angle rates eta_dot (the paper's Omega)"),
    "body_rate_radps": ("float[3]", "rad/s, body FLU", "angular velocity (what a gyro sees)"),
}

TOPIC_FIELDS: dict[str, dict[str, tuple[str, str, str]]] = {
    "state": {
        "estimator": ("str", "", "estimator name: ekf | mocap | truth"),
        "estimate": ("object", "see STATE_FIELDS", "the estimate the controller flies on"),
        "truth": ("object|null", "see STATE_FIELDS", "plant ground truth, null if unknown"),
    },
    "reference": {
        "source": ("str", "", "what produced it: hold, takeoff, land, a trajectory name"),
        "position_m": ("float[3]", "m, world ENU", "desired position"),
        "velocity_mps": ("float[3]", "m/s, world ENU", "its first derivative"),
        "accel_mps2": ("float[3]", "m/s^2, world ENU", "its second derivative"),
        "jerk_mps3": ("float[3]", "m/s^3, world ENU", "its third derivative"),
        "yaw_rad": ("float", "rad", "desired yaw psi_d"),
        "yaw_rate_radps": ("float", "rad/s", "its derivative"),
        "yaw_accel_radps2": ("float", "rad/s^2", "its second derivative"),
    },
    "control": {
        "controller": ("str", "", "control law name: ft | pid | smc"),
        "u_commanded": ("float[4]", "N, then moments", "(u1 thrust, u2, u3, u4) the law asks"),
        "u_applied": (
            "float[4]",
            "N, then moments",
            "the same saturated: u1 in [0, 9] N, |u2..u4| <= 8",
        ),
        "saturated": ("bool[4]", "", "per input: applied differs from commanded"),
        "internals": (
            "object",
            "per key",
            "controller signals: errors, auxiliary states lambda1..4, "
            "desired roll/pitch...; each a number or an array",
        ),
    },
    "observer": {
        "controller": ("str", "", "control law name"),
        "signals": (
            "object",
            "per key",
            "disturbance estimates (D_t_hat m/s^2 world ENU, "
            "D_tau_hat rad/s^2) and network weight norms (W1/W2)",
        ),
    },
    "timing": {
        "period_error_us": ("object", "us", "|period - nominal|: rolling {n,p50,p90,p99,p999,max}"),
        "sensor_to_actuator_us": ("object", "us", "HIL_SENSOR in -> HIL_ACTUATOR_CONTROLS out"),
        "controller_us": ("object", "us", "controller compute time"),
        "estimator_us": ("object", "us", "estimator compute time"),
        "rate_hz": ("float", "Hz", "nominal loop rate"),
        "iterations": ("int", "", "loop iterations since start"),
        "late_iterations": ("int", "", "iterations later than one period past their deadline"),
        "window": ("int", "samples", "length of the rolling window"),
        "telemetry_dropped": ("int", "", "samples the tap's queue dropped since start"),
    },
    "status": {
        "armed": ("bool", "", "motors armed"),
        "mode": ("str", "", "flight mode: disarmed, takeoff, hold, mission, land..."),
        "failsafe": ("str|null", "", "active failsafe reason, null if none"),
        "estimator_healthy": ("bool", "", "estimator health check passes"),
        "lockstep": ("bool", "", "clock is the plant's simulation time"),
        "home_m": ("list|null", "m", "home, world ENU from the local origin; null until set"),
    },
}

# Which ControlOutput.internals keys go to `observer` rather than `control.internals`: the
# observer estimates (names with "hat") and the RBF weight norms (W1..., "w_norm", "nn_").
OBSERVER_MARKERS = ("hat", "W1", "W2", "w_norm", "nn_", "obs_")


def is_observer_key(key: str) -> bool:
    return any(m in key for m in OBSERVER_MARKERS)


def vehicle_state_dict(s: VehicleState) -> dict[str, Any]:
    return {
        "position_m": s.position_m,
        "velocity_mps": s.velocity_mps,
        "euler_rad": s.euler_rad,
        "euler_rate_radps": s.euler_rate_radps,
        "body_rate_radps": s.body_rate_radps,
    }


def state_payload(
    estimate: VehicleState, truth: VehicleState | None = None, estimator: str = ""
) -> dict[str, Any]:
    return {
        "estimator": estimator,
        "estimate": vehicle_state_dict(estimate),
        "truth": None if truth is None else vehicle_state_dict(truth),
    }


def reference_payload(ref: Reference, source: str = "") -> dict[str, Any]:
    return {
        "source": source,
        "position_m": ref.position_m,
        "velocity_mps": ref.velocity_mps,
        "accel_mps2": ref.accel_mps2,
        "jerk_mps3": ref.jerk_mps3,
        "yaw_rad": ref.yaw_rad,
        "yaw_rate_radps": ref.yaw_rate_radps,
        "yaw_accel_radps2": ref.yaw_accel_radps2,
    }


def saturation_flags(out: ControlOutput, tol: float = 1e-9) -> tuple[bool, ...]:
    return tuple(abs(c - a) > tol for c, a in zip(out.u_commanded, out.u_applied, strict=True))


def control_payload(out: ControlOutput, controller: str = "") -> dict[str, Any]:
    return {
        "controller": controller,
        "u_commanded": out.u_commanded,
        "u_applied": out.u_applied,
        "saturated": saturation_flags(out),
        "internals": {k: v for k, v in out.internals.items() if not is_observer_key(k)},
    }


def observer_payload(out: ControlOutput, controller: str = "") -> dict[str, Any]:
    return {
        "controller": controller,
        "signals": {k: v for k, v in out.internals.items() if is_observer_key(k)},
    }


def status_payload(
    armed: bool,
    mode: str,
    failsafe: str | None = None,
    estimator_healthy: bool = True,
    lockstep: bool = False,
    home_m: Sequence[float] | None = None,
) -> dict[str, Any]:
    return {
        "armed": bool(armed),
        "mode": mode,
        "failsafe": failsafe,
        "estimator_healthy": bool(estimator_healthy),
        "lockstep": bool(lockstep),
        "home_m": None if home_m is None else [float(v) for v in home_m],
    }


def timing_payload(loop_timing: Any) -> dict[str, Any]:
    """From an `autopilot.timing.LoopTiming` (rolling percentiles + counters); the tap adds
    `telemetry_dropped` itself when it serialises the sample."""
    return loop_timing.payload()


def check_payload(topic: str, doc: Mapping[str, Any]) -> list[str]:
    """Problems with one received sample (envelope + topic fields); empty list = valid."""
    problems = []
    for k in ENVELOPE_FIELDS:
        if k not in doc:
            problems.append(f"missing envelope field {k!r}")
    if doc.get("schema") != SCHEMA_VERSION:
        problems.append(f"schema is {doc.get('schema')!r}, expected {SCHEMA_VERSION}")
    if doc.get("topic") != topic:
        problems.append(f"topic is {doc.get('topic')!r}, expected {topic!r}")
    fields = TOPIC_FIELDS.get(topic)
    if fields is None:
        return [*problems, f"unknown topic {topic!r}"]
    for k in fields:
        if k not in doc:
            problems.append(f"missing field {k!r}")
    extra = set(doc) - set(fields) - set(ENVELOPE_FIELDS)
    if extra:
        problems.append(f"undocumented fields {sorted(extra)}")
    return problems
