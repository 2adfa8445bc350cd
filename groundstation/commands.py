"""Vehicle commands on top of `VehicleLink`: each sends, waits for the ACK and checks it.

User frame for positions (`goto`, trajectories, waypoints, offboard): X north, Y east in metres
from home, Z up in metres above home. MAVLink carries local NED (z down) or geodetic
coordinates; the conversion is `quadsil.frames` (GeoOrigin from HOME_POSITION), nowhere else.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from groundstation import userframe
from groundstation.link import GsError, Rejected, UsageError, VehicleLink
from quadsil import px4modes
from quadsil.frames import GeoOrigin

MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_DO_REPOSITION = 192
MAV_CMD_MISSION_START = 300
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_USER_1 = 31010  # quadsil: QUADSIL_TRAJECTORY
ARM_FORCE_MAGIC = 21196
MAV_FRAME_GLOBAL = 0
MAV_DO_REPOSITION_FLAGS_CHANGE_MODE = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
MSG_ID_HOME_POSITION = 242
MSG_ID_AUTOPILOT_VERSION = 148

# MAV_CMD_USER_1 param1: the onboard trajectory library's ids
TRAJECTORIES = {"paper": 0, "circle": 1, "helix": 2, "figure8": 3, "hover": 4}

LANDED_STATE = {0: "undefined", 1: "on ground", 2: "in air", 3: "taking off", 4: "landing"}


def is_armed(hb) -> bool:
    return bool(hb.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)


def mode_name(hb) -> str:
    m = px4modes.decode(hb.custom_mode)
    return m.name if m is not None else f"custom 0x{hb.custom_mode:08x}"


def arm(link: VehicleLink, force: bool = False, wait_s: float = 0.0):
    """Arm; with wait_s > 0, retry a rejected arm (pre-arm checks still failing, e.g. the
    estimator converging) until accepted or wait_s has passed."""
    end = time.monotonic() + wait_s
    while True:
        res = link.command_long(MAV_CMD_COMPONENT_ARM_DISARM, [1, ARM_FORCE_MAGIC if force else 0])
        if res.ok or time.monotonic() >= end:
            link.require(res, "arm")
            break
        link.drain(0.5)
    _wait_armed(link, True)
    return res


def disarm(link: VehicleLink, force: bool = False):
    res = link.require(
        link.command_long(MAV_CMD_COMPONENT_ARM_DISARM, [0, ARM_FORCE_MAGIC if force else 0]),
        "disarm",
    )
    _wait_armed(link, False)
    return res


def _wait_armed(link: VehicleLink, armed: bool, timeout_s: float = 3.0) -> None:
    """The ACK says accepted; the next heartbeat shows the effect."""
    hb = link.wait_for(lambda m: is_armed(m) == armed, "HEARTBEAT", timeout_s)
    if hb is None:
        raise GsError(
            f"vehicle accepted but heartbeat does not show {'armed' if armed else 'disarmed'}"
        )


def home(link: VehicleLink, timeout_s: float = 1.5) -> GeoOrigin:
    """Home from HOME_POSITION (cached, else asked for with REQUEST_MESSAGE). A vehicle that
    sends none: the local frame's origin, from GLOBAL_POSITION_INT and LOCAL_POSITION_NED
    of the same moment (PX4's LOCAL_POSITION_NED is relative to that origin)."""
    m = link.last.get("HOME_POSITION")
    if m is None:
        m = link.request_message(MSG_ID_HOME_POSITION, "HOME_POSITION", timeout_s)
    if m is not None:
        return GeoOrigin(m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3)
    gp = link.last.get("GLOBAL_POSITION_INT") or link.recv("GLOBAL_POSITION_INT", 1.0)
    lp = link.recv("LOCAL_POSITION_NED", 1.0)
    if gp is None or lp is None:
        raise GsError("vehicle sent no HOME_POSITION: cannot convert positions from home")
    here = GeoOrigin(gp.lat * 1e-7, gp.lon * 1e-7, gp.alt * 1e-3)
    lat, lon, alt = here.ned_to_geodetic(-lp.x, -lp.y, -lp.z)
    return GeoOrigin(lat, lon, alt)


def takeoff(link: VehicleLink, alt_m: float | None):
    """Take off to alt_m above home (None: the vehicle's MIS_TAKEOFF_ALT)."""
    amsl = math.nan
    if alt_m is not None:
        if not math.isfinite(alt_m) or alt_m <= 0:
            raise UsageError(f"takeoff altitude must be > 0 m, got {alt_m}")
        amsl = home(link).alt_m + alt_m
    params = [0, 0, 0, math.nan, math.nan, math.nan, amsl]
    return link.require(link.command_long(MAV_CMD_NAV_TAKEOFF, params), "takeoff")


def land(link: VehicleLink):
    return link.require(link.command_long(MAV_CMD_NAV_LAND), "land")


def set_mode(link: VehicleLink, name: str):
    try:
        mode = px4modes.lookup(name)
    except KeyError as e:
        raise UsageError(str(e.args[0])) from None
    params = [px4modes.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode.main, mode.sub]
    res = link.require(link.command_long(MAV_CMD_DO_SET_MODE, params), f"mode {mode.name}")
    hb = link.wait_for(lambda m: mode_name(m) == mode.name, "HEARTBEAT", 3.0)
    if hb is None:
        raise GsError(f"vehicle accepted mode {mode.name} but its heartbeat does not show it")
    return res


def goto(link: VehicleLink, north_m: float, east_m: float, up_m: float, yaw_deg: float | None):
    """DO_REPOSITION as COMMAND_INT in MAV_FRAME_GLOBAL (AMSL), from home-relative X/Y/Z."""
    for v in (north_m, east_m, up_m):
        if not math.isfinite(v):
            raise UsageError("goto: X, Y and Z must be finite numbers")
    lat, lon, alt = home(link).ned_to_geodetic(north_m, east_m, -up_m)
    yaw = math.nan if yaw_deg is None else math.radians(yaw_deg)
    res = link.command_int(
        MAV_CMD_DO_REPOSITION,
        MAV_FRAME_GLOBAL,
        [-1, MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, yaw],
        x=round(lat * 1e7),
        y=round(lon * 1e7),
        z=alt,
    )
    return link.require(res, "goto")


@dataclass
class TrajectoryRequest:
    name: str
    size_m: float | None = None
    rate_radps: float | None = None
    duration_s: float | None = None
    origin_neu_m: tuple[float | None, float | None, float | None] = (None, None, None)

    def params(self) -> list[float]:
        if self.name not in TRAJECTORIES:
            raise UsageError(
                f"unknown trajectory {self.name!r}; known: {', '.join(TRAJECTORIES)}, waypoints"
            )

        def nan(v: float | None) -> float:
            return math.nan if v is None else float(v)

        o = self.origin_neu_m
        return [
            TRAJECTORIES[self.name],
            nan(self.size_m),
            nan(self.rate_radps),
            nan(self.duration_s),
            nan(o[0]),
            nan(o[1]),
            nan(o[2]),
        ]


def start_trajectory(link: VehicleLink, req: TrajectoryRequest):
    res = link.command_long(MAV_CMD_USER_1, req.params())
    return link.require(res, f"trajectory {req.name}")


def wait_trajectory(
    link: VehicleLink,
    timeout_s: float,
    on_progress=None,
    done_mode: str = "AUTO.LOITER",
    start_timeout_s: float = 5.0,
) -> float:
    """Follow a running trajectory (or mission) until the vehicle is back in `done_mode`.
    Progress from NAMED_VALUE_FLOAT "traj_prog" (0..1). Returns the last progress seen."""
    end = time.monotonic() + timeout_s
    started = False
    start_end = time.monotonic() + start_timeout_s
    prog = 0.0
    while time.monotonic() < end:
        m = link.recv(["HEARTBEAT", "NAMED_VALUE_FLOAT"], min(1.0, end - time.monotonic()))
        if m is None:
            continue
        if m.get_type() == "NAMED_VALUE_FLOAT":
            name = m.name.decode() if isinstance(m.name, bytes) else m.name
            if name.rstrip("\x00") == "traj_prog":
                prog = float(m.value)
                started = True
                if on_progress:
                    on_progress(prog)
            continue
        mode = mode_name(m)
        if mode != done_mode:
            started = True
        elif started:
            if on_progress:
                on_progress(1.0)
            return max(prog, 1.0)
        elif time.monotonic() > start_end:
            return prog  # never left done_mode: it was over before we looked
        if not is_armed(m):
            raise Rejected("vehicle disarmed during the trajectory")
    raise GsError(f"trajectory not finished within {timeout_s:g} s (progress {prog:.0%})")


LANDED_IN_AIR = 2


def wait_takeoff_done(link: VehicleLink, timeout_s: float):
    """After an accepted takeoff: until the vehicle holds in the air (AUTO.LOITER with
    EXTENDED_SYS_STATE in air, or AUTO.LOITER after AUTO.TAKEOFF was seen). A short climb
    can be over between two 1 Hz heartbeats, so AUTO.TAKEOFF itself may never be seen."""
    seen = [False]

    def done(m) -> bool:
        mode = mode_name(m)
        seen[0] = seen[0] or mode == "AUTO.TAKEOFF"
        ext = link.last.get("EXTENDED_SYS_STATE")
        in_air = ext is not None and ext.landed_state == LANDED_IN_AIR
        if not is_armed(m):
            raise Rejected("vehicle disarmed during the takeoff")
        return mode == "AUTO.LOITER" and (seen[0] or in_air)

    hb = link.wait_for(done, "HEARTBEAT", timeout_s)
    if hb is None:
        raise GsError(f"takeoff not finished within {timeout_s:g} s")
    return hb


def wait_mode(link: VehicleLink, name: str, timeout_s: float):
    hb = link.wait_for(lambda m: mode_name(m) == name, "HEARTBEAT", timeout_s)
    if hb is None:
        raise GsError(f"vehicle not in {name} within {timeout_s:g} s")
    return hb


def wait_disarmed(link: VehicleLink, timeout_s: float):
    hb = link.wait_for(lambda m: not is_armed(m), "HEARTBEAT", timeout_s)
    if hb is None:
        raise GsError(f"vehicle still armed after {timeout_s:g} s")
    return hb


MAV_SYS_STATUS_PREARM_CHECK = 1 << 28


def _sensor_name(bit: int) -> str:
    from pymavlink.dialects.v20 import common

    e = common.enums["MAV_SYS_STATUS_SENSOR"].get(bit)
    name = e.name if e is not None else f"bit{bit.bit_length() - 1}"
    return name.removeprefix("MAV_SYS_STATUS_").removeprefix("SENSOR_").lower()


def sys_health(m) -> dict:
    """SYS_STATUS -> battery, load, the pre-arm check and the unhealthy subsystems (those
    present and enabled whose health bit is clear)."""
    present, enabled = m.onboard_control_sensors_present, m.onboard_control_sensors_enabled
    health = m.onboard_control_sensors_health
    bad = present & enabled & ~health & ~MAV_SYS_STATUS_PREARM_CHECK
    out = {
        "voltage_v": m.voltage_battery / 1000.0 if m.voltage_battery != 65535 else None,
        "remaining_pct": m.battery_remaining if m.battery_remaining >= 0 else None,
        "load_pct": m.load / 10.0,
        "unhealthy": [_sensor_name(1 << i) for i in range(32) if bad >> i & 1],
    }
    if present & MAV_SYS_STATUS_PREARM_CHECK:
        out["prearm_ok"] = bool(health & MAV_SYS_STATUS_PREARM_CHECK)
    return out


@dataclass
class Status:
    sysid: int
    mode: str
    armed: bool
    system_status: int
    position_neu_m: tuple[float, float, float] | None  # from home (position_frame)
    velocity_neu_mps: tuple[float, float, float] | None
    attitude_deg: tuple[float, float, float] | None  # roll, pitch, yaw (NED/FRD, as MAVLink)
    landed: str | None
    battery: dict | None
    link: dict
    texts: list[str]
    position_frame: str = userframe.FROM_HOME

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def status(link: VehicleLink, listen_s: float = 1.5) -> Status:
    """Wait for a heartbeat, listen a moment, then summarise what the vehicle told us."""
    hb = link.wait_heartbeat()
    t0, n0 = time.monotonic(), link.received
    link.drain(listen_s)
    hb = link.last.get("HEARTBEAT", hb)
    lp = link.last.get("LOCAL_POSITION_NED")
    att = link.last.get("ATTITUDE")
    ext = link.last.get("EXTENDED_SYS_STATE")
    sys_ = link.last.get("SYS_STATUS")
    pos = vel = None
    hp = link.last.get("HOME_POSITION")
    if hp is None and lp is not None:
        hp = link.request_message(MSG_ID_HOME_POSITION, "HOME_POSITION", 0.5)
    home_ned = None if hp is None else (hp.x, hp.y, hp.z)
    if lp is not None:
        pos = userframe.neu_from_ned((lp.x, lp.y, lp.z), home_ned)  # as commands take them
        vel = (lp.vx, lp.vy, -lp.vz)
    attd = None
    if att is not None:
        attd = tuple(math.degrees(a) for a in (att.roll, att.pitch, att.yaw))
    batt = None if sys_ is None else sys_health(sys_)
    dt = max(1e-3, time.monotonic() - t0)
    loss = getattr(link.conn, "mav_loss", 0)
    count = getattr(link.conn, "mav_count", 0)
    return Status(
        sysid=link.target_system,
        mode=mode_name(hb),
        armed=is_armed(hb),
        system_status=hb.system_status,
        position_neu_m=pos,
        velocity_neu_mps=vel,
        attitude_deg=attd,
        landed=LANDED_STATE.get(ext.landed_state) if ext is not None else None,
        battery=batt,
        link={
            "url": link.url,
            "messages_per_s": round((link.received - n0) / dt, 1),
            "loss_pct": round(100.0 * loss / max(1, loss + count), 2),
            "bad_frames": link.bad,
        },
        texts=[t for _, _, t in link.texts[-5:]],
        position_frame=userframe.FROM_HOME if home_ned else userframe.FROM_ORIGIN,
    )
