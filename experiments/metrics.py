"""The comparison's figures of merit, computed from a RunResult.

Windows as in the issue: RMS position error over t in [5, 20] s, max over [10, 20] s,
settling = first time the error enters 0.1 m and stays. Observer errors compare the estimate
with the LUMPED disturbance it can estimate, D + Delta - NN output, over [5, 20] s.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from experiments.closed_loop import DIVERGED_ERROR_M, RunResult

SETTLE_BAND_M = 0.1


def _window(t: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return (t >= lo - 1e-9) & (t <= hi + 1e-9)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def settling_time(t: np.ndarray, err: np.ndarray, band: float = SETTLE_BAND_M) -> float | None:
    """First time after which err stays <= band to the end of the run (None: never)."""
    outside = np.nonzero(~(err <= band))[0]
    if outside.size == 0:
        return float(t[0])
    last = outside[-1]
    return None if last + 1 >= t.size else float(t[last + 1])


def observer_errors(res: RunResult, lo: float = 5.0, hi: float = 20.0) -> dict[str, float] | None:
    """RMS of ||D_hat - (D + Delta - NN)|| for the position and attitude observers."""
    it = res.internals
    if "D_t_hat" not in it:
        return None
    w = _window(res.t_s, lo, hi)
    nn1 = it.get("nn1", np.zeros_like(it["D_t_hat"]))
    nn2 = it.get("nn2", np.zeros_like(it["D_tau_hat"]))
    et = it["D_t_hat"] - (res.lumped_t_mps2 - nn1)
    ea = it["D_tau_hat"] - (res.lumped_tau_radps2 - nn2)
    return {
        "position_mps2": _rms(np.linalg.norm(et[w], axis=1)),
        "attitude_radps2": _rms(np.linalg.norm(ea[w], axis=1)),
    }


def tilt_rad(euler_rad: np.ndarray) -> np.ndarray:
    """Angle between the body z axis and world up, acos(cos phi cos theta), per row (rad)."""
    c = np.cos(euler_rad[:, 0]) * np.cos(euler_rad[:, 1])
    return np.arccos(np.clip(c, -1.0, 1.0))


def flight_metrics(
    t_s: np.ndarray,
    position_m: np.ndarray,
    ref_position_m: np.ndarray,
    euler_rad: np.ndarray | None = None,
    thrust_saturated: np.ndarray | None = None,
    duration_s: float | None = None,
    aborted: bool = False,
) -> dict[str, Any]:
    """The comparison's figures of merit from plain arrays (any source: the in-process loop,
    a SIL run through the processes, a PX4 log): RMS error over [5, 20] s, max error over
    [10, 20] s, settling into 0.1 m, max tilt, altitude loss (the most the vehicle fell below
    its reference height or its starting height, whichever is lower, m),
    fraction of periods with thrust saturated, diverged (non-finite, error above
    DIVERGED_ERROR_M after 5 s, aborted, or stopped before `duration_s`). Rows of every array
    are the same instants; positions world ENU (z up)."""
    t = np.asarray(t_s, dtype=float)
    pos, ref = np.asarray(position_m, dtype=float), np.asarray(ref_position_m, dtype=float)
    err = np.linalg.norm(pos - ref, axis=1)
    w_rms, w_max = _window(t, 5.0, 20.0), _window(t, 10.0, 20.0)
    finite = bool(np.all(np.isfinite(pos)))
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    stopped_early = duration_s is not None and t.size > 0 and t[-1] < duration_s - 2 * dt
    diverged = (
        aborted
        or not finite
        or bool(np.any(err[t >= 5.0] > DIVERGED_ERROR_M))
        or bool(stopped_early)
    )
    tilt = tilt_rad(np.asarray(euler_rad, dtype=float)) if euler_rad is not None else None
    # sinking below the reference height or the starting height, whichever is lower: a
    # start below the reference, or a reference stepping up, is no loss
    sink = np.minimum(ref[:, 2], pos[0, 2]) - pos[:, 2] if t.size else np.zeros(0)
    return {
        "rms_position_error_m": _rms(err[w_rms]),
        "max_position_error_m": float(np.max(err[w_max])) if np.any(w_max) else math.nan,
        "settling_time_s": settling_time(t, err) if t.size else None,
        "max_tilt_deg": float(np.degrees(np.max(tilt))) if tilt is not None and t.size else None,
        "altitude_loss_m": float(max(0.0, np.max(sink))) if sink.size else None,
        "thrust_saturated_fraction": (
            float(np.mean(thrust_saturated)) if thrust_saturated is not None else None
        ),
        "diverged": bool(diverged),
    }


def compute_metrics(
    res: RunResult, thrust_max_n: float = 9.0, moment_max: float = 8.0
) -> dict[str, Any]:
    """Every metric of one in-process run (flight_metrics plus the controller's internals);
    `thrust_max_n`, `moment_max`: the limits the applied inputs must respect."""
    t = res.t_s
    ua, uc = res.u_applied, res.u_commanded
    sat_thrust = uc[:, 0] != ua[:, 0]
    sat_any = np.any(uc != ua, axis=1)
    base = flight_metrics(
        t,
        res.position_m,
        res.ref_position_m,
        res.euler_rad,
        sat_thrust,
        res.meta.get("duration_s"),
        res.aborted,
    )
    att_err = res.euler_rad[:, :2] - np.column_stack(
        [
            res.internals.get("phi_d", np.zeros(t.size)),
            res.internals.get("theta_d", np.zeros(t.size)),
        ]
    )
    yaw_err = np.angle(np.exp(1j * (res.euler_rad[:, 2] - res.ref_yaw_rad)))
    w_rms = _window(t, 5.0, 20.0)
    err = res.position_error_m
    out: dict[str, Any] = {
        **base,
        "any_input_saturated_fraction": float(np.mean(sat_any)),
        "max_applied_thrust_n": float(np.max(ua[:, 0])),
        "max_applied_moment": [float(v) for v in np.max(np.abs(ua[:, 1:]), axis=0)],
        "max_commanded_thrust_n": float(np.max(uc[:, 0])),
        "observer_rms_error": observer_errors(res),
        "rms_position_error_per_axis_m": [
            float(v)
            for v in np.sqrt(np.mean((res.position_m - res.ref_position_m)[w_rms] ** 2, axis=0))
        ],
        "rms_attitude_error_rad": _rms(np.linalg.norm(att_err[w_rms], axis=1)),
        "rms_yaw_error_rad": _rms(yaw_err[w_rms]),
        "moment_activity": _activity(res, 0.0),
        "moment_activity_after_5s": _activity(res, 5.0),
        "final_position_error_m": float(err[-1]) if err.size else math.nan,
        "simulated_s": float(t[-1] + res.dt_s) if t.size else 0.0,
        "wall_s": res.wall_s,
        "applied_within_limits": bool(
            np.all(ua[:, 0] >= 0.0)
            and np.all(ua[:, 0] <= thrust_max_n)
            and np.all(np.abs(ua[:, 1:]) <= moment_max)
        ),
    }
    return _clean(out)


def _activity(res: RunResult, t_from_s: float) -> float | None:
    """Mean |change of the APPLIED moments u2..u4| per control period from t_from_s on: how
    hard the law works the actuators (chattering and bang-bang transients show here)."""
    w = res.t_s >= t_from_s
    du = np.abs(np.diff(res.u_applied[w][:, 1:], axis=0))
    return float(np.mean(du)) if du.size else None


def _clean(v: Any) -> Any:
    """NaN -> None so the JSON is strict."""
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_clean(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v
