"""A tlog as a Flight for `gs plot`: any program's (MAVProxy, QGroundControl, `gs record`).

From the vehicle's messages (the first system whose HEARTBEAT is not a GCS'): positions from
LOCAL_POSITION_NED, the setpoint from POSITION_TARGET_LOCAL_NED, attitude from ATTITUDE,
home from HOME_POSITION, flight modes and armed state from HEARTBEAT (PX4's custom_mode,
MAV_MODE_FLAG_SAFETY_ARMED). Time: the vehicle's time_boot_ms, from the first one in the
file; a HEARTBEAT (which has no time) takes the time of the vehicle message before it.
"""

from __future__ import annotations

import math
from pathlib import Path

from groundstation import userframe
from groundstation.plot import Flight, _series, unwrap_deg
from quadsil import mav, px4modes

MAV_TYPE_GCS = mav.MAV_TYPE_GCS
MAV_MODE_FLAG_SAFETY_ARMED = 128


def _open(tlog: Path):
    from pymavlink import mavutil

    return mavutil.mavlink_connection(str(tlog), dialect="common", robust_parsing=True)


def home_ned(tlog: Path) -> tuple[float, float, float] | None:
    """The flight's home (local NED x, y, z, m): the first HOME_POSITION after the vehicle
    armed (PX4 sets home at arming; the one before it is the first valid estimate, which may
    still have been settling), else the first one; None without any."""
    mlog = _open(tlog)
    first = None
    armed = False
    try:
        while (m := mlog.recv_match(type=["HOME_POSITION", "HEARTBEAT"])) is not None:
            if m.get_type() == "HEARTBEAT":
                if m.type != MAV_TYPE_GCS and m.base_mode & MAV_MODE_FLAG_SAFETY_ARMED:
                    armed = True
                continue
            home = (float(m.x), float(m.y), float(m.z))
            if armed:
                return home
            first = first or home
        return first
    finally:
        mlog.close()


def _mode_name(custom_mode: int) -> str:
    m = px4modes.decode(custom_mode)
    return m.name if m is not None else f"custom 0x{custom_mode:08x}"


def load_tlog(tlog: Path) -> Flight:
    mlog = _open(tlog)
    vehicle = None
    home = None
    armed_seen = home_armed = False
    t_boot = None  # the latest time_boot_ms seen, s
    lp, tgt, att, hb = [], [], [], []
    try:
        while (m := mlog.recv_match()) is not None:
            kind = m.get_type()
            src = m.get_srcSystem()
            if kind == "HEARTBEAT" and vehicle is None and m.type != MAV_TYPE_GCS:
                vehicle = src
            if vehicle is None or src != vehicle:
                continue
            if hasattr(m, "time_boot_ms"):
                t_boot = m.time_boot_ms / 1000.0
            if kind == "HOME_POSITION" and (home is None or (armed_seen and not home_armed)):
                home, home_armed = (m.x, m.y, m.z), armed_seen  # as home_ned()
            elif kind == "LOCAL_POSITION_NED":
                lp.append((t_boot, (m.x, m.y, m.z)))
            elif kind == "POSITION_TARGET_LOCAL_NED":
                tgt.append((t_boot, (m.x, m.y, m.z), m.yaw))
            elif kind == "ATTITUDE":
                att.append((t_boot, [math.degrees(a) for a in (m.roll, m.pitch, m.yaw)]))
            elif kind == "HEARTBEAT" and t_boot is not None:
                armed = bool(m.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
                armed_seen = armed_seen or armed
                hb.append((t_boot, _mode_name(m.custom_mode), armed))
    finally:
        mlog.close()
    times = [r[0] for rows in (lp, tgt, att, hb) for r in rows if r[0] is not None]
    t0 = min(times) if times else 0.0
    f = Flight(frame=userframe.FROM_HOME if home is not None else userframe.FROM_ORIGIN, t0_s=t0)
    f.est = _series([(t - t0, list(userframe.neu_from_ned(p, home))) for t, p in lp])
    f.ref_pos = _series([(t - t0, list(userframe.neu_from_ned(p, home))) for t, p, _ in tgt])
    f.ref_heading = _series([(t - t0, [math.degrees(y)]) for t, _, y in tgt])
    f.att = _series([(t - t0, a) for t, a in att])
    unwrap_deg(f.att, 2)
    unwrap_deg(f.ref_heading, 0)
    sources: list[tuple[float, str]] = []
    for t, mode, armed in hb:
        if not sources or sources[-1][1] != mode:
            sources.append((t - t0, mode))
        if not f.armed or f.armed[-1][1] != armed:
            f.armed.append((t - t0, armed))
    f.ref_source = sources or None
    f.pos, f.pos_source = f.est, "estimate (tlog LOCAL_POSITION_NED)"
    return f
