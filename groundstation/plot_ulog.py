"""A ULog (.ulg) as a Flight for `gs plot`: PX4's onboard log, or quadsil's autopilot's own
(autopilot/flightlog.py, as `gs log download` fetches them), read with pyulog.

PX4's topics: `vehicle_local_position` (x, y, z NED m from the estimator's origin) for the
position, `trajectory_setpoint` (position[3] NED, yaw rad; NaN where a loop does not use it)
for the setpoint, `vehicle_attitude` (q, FRD to NED) for roll/pitch/heading, `home_position`
(x, y, z NED) for home, `vehicle_status` (arming_state, nav_state) for the armed spans and the
flight modes (nav_state named as PX4's custom modes, so the segments read as a tlog's).
quadsil's: `vehicle_state` (world ENU from the local origin, internal Euler angles),
`reference` (ENU, internal yaw, valid), `actuator_inputs` (u commanded and applied: the input
figure), `vehicle_status` (PX4 custom_mode, armed); it logs no home, so its figures are from
the local origin, and say so. Time: the log's microsecond timestamps, from the first sample.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from groundstation import userframe
from groundstation.link import UsageError
from groundstation.plot import Flight, Series, attitude_deg, unwrap_deg
from quadsil import frames, px4modes

# PX4 vehicle_status.nav_state (msg/versioned/VehicleStatus.msg) -> its custom mode's name
NAV_STATE = {
    0: "MANUAL", 1: "ALTCTL", 2: "POSCTL", 3: "AUTO.MISSION", 4: "AUTO.LOITER", 5: "AUTO.RTL",
    10: "ACRO", 12: "DESCEND", 13: "TERMINATION", 14: "OFFBOARD", 15: "STABILIZED",
    17: "AUTO.TAKEOFF", 18: "AUTO.LAND", 19: "AUTO.FOLLOW_TARGET", 20: "AUTO.PRECLAND",
    21: "ORBIT",
}  # fmt: skip
PX4_ARMED = 2  # vehicle_status.ARMING_STATE_ARMED
TOPICS = [
    "vehicle_local_position", "trajectory_setpoint", "vehicle_attitude", "home_position",
    "vehicle_status", "vehicle_state", "reference", "actuator_inputs",
]  # fmt: skip


def _cols(d: dict, names: list[str]) -> np.ndarray:
    return np.column_stack([np.asarray(d[n], dtype=float) for n in names])


def _changes(t: np.ndarray, values: list) -> list[tuple[float, object]]:
    out: list[tuple[float, object]] = []
    for ti, v in zip(t, values, strict=True):
        if not out or out[-1][1] != v:
            out.append((float(ti), v))
    return out


def load_ulog(path: Path) -> Flight:
    """The flight in the operator's frame (groundstation.plot's docstring); UsageError for a
    file pyulog cannot read or one with neither PX4's nor quadsil's topics."""
    try:
        from pyulog import ULog

        u = ULog(str(path), message_name_filter_list=TOPICS)
    except Exception as e:  # pyulog raises plain Exceptions on a bad header
        raise UsageError(f"{path}: not a readable ULog ({e})") from None
    data = {d.name: d.data for d in u.data_list if d.multi_id == 0}
    if "vehicle_local_position" in data:
        return _px4(data)
    if "vehicle_state" in data:
        return _quadsil(data)
    raise UsageError(
        f"{path}: no vehicle_local_position (PX4) or vehicle_state (quadsil) topic to plot"
    )


def _t0(data: dict) -> float:
    return min(float(d["timestamp"][0]) for d in data.values() if len(d["timestamp"])) * 1e-6


def _px4(data: dict) -> Flight:
    t0 = _t0(data)
    home = None
    if (hp := data.get("home_position")) is not None and len(hp["timestamp"]):
        valid = np.asarray(hp.get("valid_lpos", np.ones(len(hp["x"]))), dtype=bool)
        if valid.any():
            i = int(np.argmax(valid))  # the first valid home (set at arming)
            home = (float(hp["x"][i]), float(hp["y"][i]), float(hp["z"][i]))
    f = Flight(frame=userframe.FROM_HOME if home is not None else userframe.FROM_ORIGIN, t0_s=t0)

    def neu(d: dict, names: list[str]) -> Series:
        t = np.asarray(d["timestamp"], dtype=float) * 1e-6 - t0
        ned = _cols(d, names)
        h = np.array(home if home is not None else (0.0, 0.0, 0.0))
        return Series(t, (ned - h) * np.array([1.0, 1.0, -1.0]))

    f.est = neu(data["vehicle_local_position"], ["x", "y", "z"])
    f.pos, f.pos_source = f.est, "estimate (ULog vehicle_local_position)"
    if (sp := data.get("trajectory_setpoint")) is not None and len(sp["timestamp"]):
        f.ref_pos = neu(sp, ["position[0]", "position[1]", "position[2]"])
        f.ref_heading = Series(f.ref_pos.t, np.degrees(_cols(sp, ["yaw"])))
    if (va := data.get("vehicle_attitude")) is not None and len(va["timestamp"]):
        q = _cols(va, ["q[0]", "q[1]", "q[2]", "q[3]"])
        rpy = [
            [math.degrees(a) for a in frames.quat_to_euler(r)]
            if np.all(np.isfinite(r)) and np.any(r)
            else [math.nan] * 3
            for r in q
        ]
        f.att = Series(np.asarray(va["timestamp"], dtype=float) * 1e-6 - t0, np.array(rpy))
    if (vs := data.get("vehicle_status")) is not None and len(vs["timestamp"]):
        t = np.asarray(vs["timestamp"], dtype=float) * 1e-6 - t0
        modes = [NAV_STATE.get(int(n), f"nav_state {int(n)}") for n in vs["nav_state"]]
        armed = [int(a) == PX4_ARMED for a in vs["arming_state"]]
        f.ref_source = _changes(t, modes) or None  # type: ignore[assignment]
        f.armed = _changes(t, armed)  # type: ignore[assignment]
    unwrap_deg(f.att, 2)
    unwrap_deg(f.ref_heading, 0)
    return f


def _quadsil(data: dict) -> Flight:
    t0 = _t0(data)
    f = Flight(frame=userframe.FROM_ORIGIN, t0_s=t0)

    def t_of(d: dict) -> np.ndarray:
        return np.asarray(d["timestamp"], dtype=float) * 1e-6 - t0

    def neu(enu: np.ndarray) -> np.ndarray:  # world ENU -> N E U
        return enu[:, [1, 0, 2]]

    vs = data["vehicle_state"]
    pos = [f"position_enu_m[{i}]" for i in range(3)]
    f.est = Series(t_of(vs), neu(_cols(vs, pos)))
    f.pos, f.pos_source = f.est, "estimate (ULog vehicle_state)"
    eul = _cols(vs, [f"euler_rad[{i}]" for i in range(3)])
    f.att = Series(t_of(vs), np.array([attitude_deg(list(e)) for e in eul]))
    if (rf := data.get("reference")) is not None and len(rf["timestamp"]):
        ok = np.asarray(rf["valid"], dtype=bool)
        p = neu(_cols(rf, pos))
        p[~ok] = math.nan  # motors off: no setpoint
        f.ref_pos = Series(t_of(rf), p)
        heading = [
            userframe.heading_deg(y) if v else math.nan
            for y, v in zip(rf["yaw_rad"], ok, strict=True)
        ]
        f.ref_heading = Series(t_of(rf), np.array(heading, dtype=float)[:, None])
    if (ai := data.get("actuator_inputs")) is not None and len(ai["timestamp"]):
        f.u_cmd = Series(t_of(ai), _cols(ai, [f"u_commanded[{i}]" for i in range(4)]))
        f.u_app = Series(t_of(ai), _cols(ai, [f"u_applied[{i}]" for i in range(4)]))
    if (st := data.get("vehicle_status")) is not None and len(st["timestamp"]):
        modes = []
        for c in st["custom_mode"]:
            m = px4modes.decode(int(c))
            modes.append(m.name if m is not None else f"custom 0x{int(c):08x}")
        f.ref_source = _changes(t_of(st), modes) or None  # type: ignore[assignment]
        f.armed = _changes(t_of(st), [bool(a) for a in st["armed"]])  # type: ignore[assignment]
    unwrap_deg(f.att, 2)
    unwrap_deg(f.ref_heading, 0)
    return f
