"""Vehicle commands on top of `VehicleLink`: each sends, waits for the ACK and checks it.

Each speaks the vehicle's dialect (`groundstation.dialects`, chosen by HEARTBEAT.autopilot):
PX4 (and quadsil's autopilot) or ArduPilot; a command a vehicle cannot do raises
`dialects.Unsupported` (exit 2) before anything is sent.

User frame for positions (`goto`, trajectories, waypoints, offboard): X north, Y east in metres
from home, Z up in metres above home. MAVLink carries local NED (z down) or geodetic
coordinates; the conversion is `quadsil.frames` (GeoOrigin from HOME_POSITION), nowhere else.

Over 400 lines: one small function per vehicle command gs sends (arm, takeoff, goto, modes,
trajectories, status), each a few lines; they share the link helpers and the dialect, and
splitting them would only spread one vocabulary over several files.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from groundstation import dialects, userframe
from groundstation.link import GsError, NoVehicle, Rejected, UsageError, VehicleLink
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
    """The HEARTBEAT's mode in its autopilot's names (PX4 "AUTO.LOITER", ArduPilot "GUIDED")."""
    return dialects.mode_name(hb)


def current_mode(link: VehicleLink) -> str:
    hb = link.last.get("HEARTBEAT") or link.wait_heartbeat()
    return mode_name(hb)


def arm(link: VehicleLink, force: bool = False, wait_s: float = 0.0):
    """Arm; with wait_s > 0, retry a rejected arm (pre-arm checks still failing, e.g. the
    estimator converging) until accepted or wait_s has passed. ArduPilot is put in GUIDED
    first (its takeoff mode) unless it already is in a mode that flies from gs."""
    d = dialects.of(link)
    if d.arm_mode is not None and current_mode(link) not in (d.arm_mode, "LOITER", "AUTO"):
        set_mode(link, d.arm_mode)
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


def _heartbeat_wait_s(link: VehicleLink) -> float:
    """How long the next heartbeat may take after an accepted command: the user's --timeout,
    at least 3 s (PX4 beats at 1 Hz of its own clock, which a loaded SITL slows down)."""
    return max(3.0, float(getattr(link, "timeout_s", 3.0) or 3.0))


def _wait_armed(link: VehicleLink, armed: bool) -> None:
    """The ACK says accepted; the next heartbeat shows the effect."""
    hb = link.wait_for(lambda m: is_armed(m) == armed, "HEARTBEAT", _heartbeat_wait_s(link))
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


def home_local_ned(link: VehicleLink) -> tuple[float, float, float]:
    """Home in the vehicle's local NED frame (HOME_POSITION x, y, z; PX4's local origin is
    where its estimator started, ~0.5 m from home in SIH). (0, 0, 0) when it sends none."""
    m = link.last.get("HOME_POSITION")
    if m is None:
        m = link.request_message(MSG_ID_HOME_POSITION, "HOME_POSITION", 1.5)
    if m is None or not all(math.isfinite(v) for v in (m.x, m.y, m.z)):
        return (0.0, 0.0, 0.0)
    return (float(m.x), float(m.y), float(m.z))


def takeoff(link: VehicleLink, alt_m: float | None):
    """Take off to alt_m above home (None: the vehicle's default, PX4's MIS_TAKEOFF_ALT).
    PX4: NAV_TAKEOFF with an AMSL altitude. ArduPilot: in GUIDED, with the altitude relative
    to home."""
    if alt_m is not None and (not math.isfinite(alt_m) or alt_m <= 0):
        raise UsageError(f"takeoff altitude must be > 0 m, got {alt_m}")
    d = dialects.of(link)
    link.takeoff_alt_m = alt_m if alt_m is not None else d.default_takeoff_alt_m
    if d.takeoff_amsl:
        z = math.nan if alt_m is None else home(link).alt_m + alt_m
    else:
        z = float(link.takeoff_alt_m)
        if current_mode(link) != d.arm_mode:
            set_mode(link, d.arm_mode)
    params = [0, 0, 0, math.nan if d.takeoff_amsl else 0.0, math.nan, math.nan, z]
    return link.require(link.command_long(MAV_CMD_NAV_TAKEOFF, params), "takeoff")


def land(link: VehicleLink):
    return link.require(link.command_long(MAV_CMD_NAV_LAND), "land")


def set_mode(link: VehicleLink, name: str):
    """MAV_CMD_DO_SET_MODE in the vehicle's encoding; Unsupported when it has no such mode.
    Waits until a heartbeat shows the mode."""
    mode, params = dialects.of(link).lookup_mode(name)
    res = link.require(link.command_long(MAV_CMD_DO_SET_MODE, params), f"mode {mode}")
    hb = link.wait_for(lambda m: mode_name(m) == mode, "HEARTBEAT", _heartbeat_wait_s(link))
    if hb is None:
        raise GsError(f"vehicle accepted mode {mode} but its heartbeat does not show it")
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


MAV_RESULT_UNSUPPORTED = 3
STREAM_SILENCE_S = 5.0  # no heartbeat this long while streaming: the vehicle is gone


def start_trajectory(link: VehicleLink, req: TrajectoryRequest):
    """quadsil's onboard MAV_CMD_USER_1 where the vehicle has it; a vehicle that answers
    UNSUPPORTED (real PX4), or an ArduPilot, gets the trajectory streamed from gs
    (`groundstation.trajstream`): then `link.streamer` is set and `wait_trajectory` (which
    must run for the stream to go on) flies it to the end."""
    p = req.params()
    d = dialects.of(link)
    if d.may_have_onboard_trajectory:
        res = link.command_long(MAV_CMD_USER_1, p)
        if res.result != MAV_RESULT_UNSUPPORTED:
            return link.require(res, f"trajectory {req.name}")
    return stream_trajectory(link, req)


def stream_trajectory(link: VehicleLink, req: TrajectoryRequest):
    """Start streaming `req` from gs: the plan from where the vehicle is, the mode switch
    (PX4 OFFBOARD after 1 s of stream, ArduPilot GUIDED), then the plan's clock."""
    from groundstation import trajstream

    d = dialects.of(link)
    hb = link.last.get("HEARTBEAT") or link.wait_heartbeat()
    if not is_armed(hb):
        raise Rejected(f"trajectory {req.name}: the vehicle is not armed (take off first)")
    lp = link.recv("LOCAL_POSITION_NED", 2.0)
    if lp is None:
        raise GsError("vehicle sends no LOCAL_POSITION_NED: cannot stream a trajectory")
    here = (lp.x, lp.y, lp.z)
    o = req.origin_neu_m
    if all(v is None for v in o):
        origin = here
    else:
        hx, hy, hz = home_local_ned(link)
        origin = (
            hx + o[0] if o[0] is not None else here[0],
            hy + o[1] if o[1] is not None else here[1],
            hz - o[2] if o[2] is not None else here[2],
        )
    dflt = trajstream.DEFAULTS[req.name]
    duration = req.duration_s if req.duration_s is not None else float(dflt["duration"])
    f = trajstream.shape(req.name, req.size_m, req.rate_radps)
    plan = trajstream.Plan.make(f, duration, origin, here)
    att = link.last.get("ATTITUDE")
    s = trajstream.Streamer(link, plan, att.yaw if att is not None else None)
    try:
        link.drain(1.0)  # PX4: the stream must be alive before OFFBOARD
        if mode_name(link.last.get("HEARTBEAT", hb)) != d.setpoint_mode:
            set_mode(link, d.setpoint_mode)
    except BaseException:
        s.stop()
        raise
    s.start_clock()
    link.streamer = s
    return s


def follow_stream(link: VehicleLink, timeout_s: float, on_progress=None) -> float:
    """Stream the trajectory `stream_trajectory` started to its end, hold its end point,
    then put the vehicle in its hold mode. Progress 0..1 from the plan's clock. The tracking
    error seen stays in `link.last_tracking` (trajstream.Streamer.tracking)."""
    from groundstation import trajstream

    s = link.streamer
    end = time.monotonic() + timeout_s
    try:
        while True:
            t = s.elapsed_s()
            if on_progress:
                on_progress(s.plan.progress(t))
            if t >= s.plan.total_s + trajstream.HOLD_END_S:
                break
            if time.monotonic() > end:
                raise GsError(f"trajectory not finished within {timeout_s:g} s")
            hb = link.recv("HEARTBEAT", 0.25)
            silent = time.monotonic() - link.last_wall.get("HEARTBEAT", time.monotonic())
            if silent > max(STREAM_SILENCE_S, link.timeout_s):
                raise NoVehicle(f"vehicle silent for {silent:.0f} s: trajectory stopped")
            if hb is not None and not is_armed(hb):
                raise Rejected("vehicle disarmed during the trajectory")
            if hb is not None and mode_name(hb) != dialects.of(link).setpoint_mode:
                raise Rejected(f"vehicle left {dialects.of(link).setpoint_mode} "
                               f"(now {mode_name(hb)}): trajectory stopped")  # fmt: skip
        d = dialects.of(link)
        if d.hold_mode != d.setpoint_mode:
            set_mode(link, d.hold_mode)
    finally:
        s.stop()
        link.streamer = None
        link.last_tracking = s.tracking()
    return 1.0


def wait_trajectory(
    link: VehicleLink,
    timeout_s: float,
    on_progress=None,
    done_mode: str | None = None,
    start_timeout_s: float = 5.0,
) -> float:
    """Follow a running trajectory (or mission) until the vehicle is back in `done_mode`
    (default: its dialect's hold mode). Progress from NAMED_VALUE_FLOAT "traj_prog" (0..1).
    Returns the last progress seen. A trajectory streamed from gs is flown to its end here."""
    if getattr(link, "streamer", None) is not None:
        return follow_stream(link, timeout_s, on_progress)
    done_mode = done_mode or dialects.of(link).hold_mode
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


TAKEOFF_DONE_FRACTION = 0.95  # ArduCopter: its GUIDED takeoff ends at 95-100 % of the target


def wait_takeoff_done(link: VehicleLink, timeout_s: float):
    """After an accepted takeoff: until the vehicle holds in the air. PX4: AUTO.LOITER with
    EXTENDED_SYS_STATE in air, or AUTO.LOITER after AUTO.TAKEOFF was seen (a short climb can
    be over between two 1 Hz heartbeats, so AUTO.TAKEOFF itself may never be seen).
    ArduPilot (no takeoff mode to leave), and PX4 when the altitude was given: the relative
    altitude reaches 95 % of the target."""
    if dialects.of(link) is dialects.ARDUPILOT:
        return _wait_relative_alt(link, getattr(link, "takeoff_alt_m", None), timeout_s)
    seen = [False]

    def done(m) -> bool:
        mode = mode_name(m)
        seen[0] = seen[0] or mode == "AUTO.TAKEOFF"
        ext = link.last.get("EXTENDED_SYS_STATE")
        in_air = ext is not None and ext.landed_state == LANDED_IN_AIR
        if not is_armed(m):
            raise Rejected("vehicle disarmed during the takeoff")
        return mode == "AUTO.LOITER" and (seen[0] or in_air)

    end = time.monotonic() + timeout_s
    hb = link.wait_for(done, "HEARTBEAT", timeout_s)
    if hb is None:
        raise GsError(f"takeoff not finished within {timeout_s:g} s")
    if link.takeoff_alt_m is not None:
        # PX4 ends AUTO.TAKEOFF within its acceptance radius (NAV_MC_ALT_RAD) of the target
        # and finishes the climb in AUTO.LOITER: wait for the altitude too.
        _wait_relative_alt(link, link.takeoff_alt_m, max(0.1, end - time.monotonic()))
    return hb


def _wait_relative_alt(link: VehicleLink, alt_m: float | None, timeout_s: float):
    if alt_m is None:
        raise UsageError("wait for takeoff: no target altitude known")
    goal = TAKEOFF_DONE_FRACTION * alt_m

    def done(m) -> bool:
        if m.get_type() == "HEARTBEAT":
            if not is_armed(m):
                raise Rejected("vehicle disarmed during the takeoff")
            return False
        return m.relative_alt / 1000.0 >= goal

    m = link.wait_for(done, ["GLOBAL_POSITION_INT", "HEARTBEAT"], timeout_s)
    if m is None:
        raise GsError(f"takeoff not finished within {timeout_s:g} s")
    return m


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
    autopilot: str  # the dialect gs speaks to it: PX4, ArduPilot, or MAV_AUTOPILOT_<name>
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
    link.wait_heartbeat()
    t0, n0 = time.monotonic(), link.received
    link.drain(listen_s)
    return summarise(link, time.monotonic() - t0, link.received - n0)


def summarise(link: VehicleLink, window_s: float, received: int, ask_home: bool = True) -> Status:
    """The Status from the messages the link has cached (`received` of them in the last
    `window_s`, for the rate); `ask_home`: ask for HOME_POSITION if none came (up to 0.5 s),
    else positions stay from the local origin until one comes (`gs watch` asks once)."""
    hb = link.last["HEARTBEAT"]
    lp = link.last.get("LOCAL_POSITION_NED")
    att = link.last.get("ATTITUDE")
    ext = link.last.get("EXTENDED_SYS_STATE")
    sys_ = link.last.get("SYS_STATUS")
    pos = vel = None
    hp = link.last.get("HOME_POSITION")
    if hp is None and lp is not None and ask_home:
        hp = link.request_message(MSG_ID_HOME_POSITION, "HOME_POSITION", 0.5)
    home_ned = None
    if hp is not None and all(math.isfinite(v) for v in (hp.x, hp.y, hp.z)):
        home_ned = (hp.x, hp.y, hp.z)
    if lp is not None:
        pos = userframe.neu_from_ned((lp.x, lp.y, lp.z), home_ned)  # as commands take them
        vel = (lp.vx, lp.vy, -lp.vz)
    attd = None
    if att is not None:
        attd = tuple(math.degrees(a) for a in (att.roll, att.pitch, att.yaw))
    batt = None if sys_ is None else sys_health(sys_)
    dt = max(1e-3, window_s)
    loss = getattr(link.conn, "mav_loss", 0)
    count = getattr(link.conn, "mav_count", 0)
    d = dialects.DIALECTS.get(hb.autopilot)
    return Status(
        sysid=link.target_system,
        autopilot=d.name if d is not None else dialects.autopilot_name(hb.autopilot),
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
            "messages_per_s": round(received / dt, 1),
            "loss_pct": round(100.0 * loss / max(1, loss + count), 2),
            "bad_frames": link.bad,
        },
        texts=[t for _, _, t in link.texts[-5:]],
        position_frame=userframe.FROM_HOME if home_ned else userframe.FROM_ORIGIN,
    )
