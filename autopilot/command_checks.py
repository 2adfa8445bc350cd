"""Pure checks of command arguments: MAV_CMD_USER_1 (library trajectory) requests and the
trajectories they build, SET_MESSAGE_INTERVAL intervals. No state, no I/O: the command
handlers (`autopilot.commands`) call them and turn a problem into a DENIED with its reason.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from autopilot.flight import offboard

# MAV_CMD_USER_1 param1 -> library name; param2/3/4 -> its size/rate/duration keywords.
TRAJECTORY_IDS = {0: "paper", 1: "circle", 2: "helix", 3: "figure8", 4: "hover"}
_TRAJ_KW = {
    "paper": (None, None, "duration_s"),
    "circle": ("radius_m", "omega_radps", "duration_s"),
    "helix": ("radius_m", "omega_radps", "duration_s"),
    "figure8": ("a_m", "omega_radps", "duration_s"),
    "hover": (None, None, "duration_s"),
}


def trajectory_request(p: list[float]) -> tuple[str, dict[str, float]]:
    """(library name, keyword arguments) of a MAV_CMD_USER_1; ValueError when malformed."""
    if not math.isfinite(p[0]) or int(p[0]) not in TRAJECTORY_IDS or p[0] != int(p[0]):
        raise ValueError(f"unknown trajectory id {p[0]:g} (known: {TRAJECTORY_IDS})")
    name = TRAJECTORY_IDS[int(p[0])]
    kw: dict[str, float] = {}
    for key, value in zip(_TRAJ_KW[name], p[1:4], strict=True):
        if math.isnan(value):
            continue  # NaN: the library default
        if key is None:
            continue
        if not math.isfinite(value) or value <= 0:
            raise ValueError(f"{key} must be a positive number, got {value:g}")
        kw[key] = float(value)
    if name == "figure8" and "a_m" in kw:
        kw["b_m"] = kw["a_m"]
    # The command's origin (params 5-7) is the shape's centre: no built-in offset.
    if name in ("circle", "helix", "figure8"):
        kw["center_m"] = (0.0, 0.0, 0.0)
    elif name == "hover":
        kw["position_m"] = (0.0, 0.0, 0.0)
    if kw.get("duration_s", 0.0) > 3600.0:
        raise ValueError("duration_s above one hour")
    return name, kw


# SET_MESSAGE_INTERVAL: the fastest stream asked for (the QS_SR_*_HZ parameters' limit).
MAX_STREAM_HZ = 500.0
# MAV_CMD_USER_1: the trajectory is checked at this many evenly spaced times before it flies,
# against the geofence and the offboard setpoint bounds (absurd, not merely fast). It runs in
# the loop thread: ~3 us a sample, so 200 keep the stall under one 500 Hz period (1 000 cost
# ~5 ms: deadline misses in the soak). Between samples the in-flight geofence still holds.
TRAJ_CHECK_SAMPLES = 200
TRAJ_MAX_SPEED_MPS = offboard.MAX_ABS_VELOCITY_MPS
TRAJ_MAX_ACCEL_MPS2 = offboard.MAX_ABS_ACCEL_MPS2


def interval_problem(interval_us: float) -> str | None:
    """Why a SET_MESSAGE_INTERVAL interval (us; -1 off, 0 default) is refused, or None."""
    if not math.isfinite(interval_us):
        return f"interval {interval_us} us"
    if interval_us < 0 and interval_us != -1:
        return f"{interval_us:g} us (-1 off, 0 default)"
    if 0 < interval_us < 1e6 / MAX_STREAM_HZ:
        return f"faster than {MAX_STREAM_HZ:g} Hz: {interval_us:g} us"
    return None


def trajectory_problem(
    traj: Any,
    inside: Callable[[tuple[float, float, float]], bool],
    samples: int = TRAJ_CHECK_SAMPLES,
) -> str | None:
    """Why a trajectory (local ENU) must not be flown, or None: a sample not finite, outside
    the fence (`inside`), or faster / harder than the offboard bounds. Sampled evenly over its
    first hour, and at its end (where a long blend to a far origin arrives)."""
    d = traj.duration_s
    if math.isnan(d) or d < 0:
        return f"duration {d}"
    horizon = min(d, 3600.0)
    times = [horizon * k / samples for k in range(samples + 1)]
    for t in times + ([d] if math.isfinite(d) and d > horizon else []):
        r = traj.sample(t)
        if not all(math.isfinite(v) for v in (*r.position_m, *r.velocity_mps, *r.accel_mps2)):
            return f"not finite at t = {t:.1f} s"
        speed, accel = math.hypot(*r.velocity_mps), math.hypot(*r.accel_mps2)
        if speed > TRAJ_MAX_SPEED_MPS:
            return f"{speed:.3g} m/s > {TRAJ_MAX_SPEED_MPS:g} m/s at t = {t:.1f} s"
        if accel > TRAJ_MAX_ACCEL_MPS2:
            return f"{accel:.3g} m/s^2 > {TRAJ_MAX_ACCEL_MPS2:g} at t = {t:.1f} s"
        if not inside(r.position_m):
            return f"leaves the geofence at t = {t:.1f} s"
    return None


def neu_to_enu(neu: tuple[float, ...]) -> tuple[float, float, float]:
    """(north, east, up) with NaN kept -> ENU, NaN kept: the 'use current position' marker."""
    return (float(neu[1]), float(neu[0]), float(neu[2]))
