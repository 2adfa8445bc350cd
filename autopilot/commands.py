"""MAVLink commands (COMMAND_LONG / COMMAND_INT): one handler per MAV_CMD, and the service
that dispatches them, answers retransmissions and sends COMMAND_ACK.

A handler is a plain function `(vehicle, endpoint, params, frame) -> (MAV_RESULT, reason)`:
`params` are the seven command parameters as floats (COMMAND_INT's x, y, z as 5-7), `frame`
the COMMAND_INT frame or -1 for COMMAND_LONG, `reason` a STATUSTEXT for a refusal ("" none).
It reaches the vehicle only through the `Vehicle` protocol below. To add a command: write the
function here (or in its own module) and add it to `HANDLERS`, or call
`CommandService.register(MAV_CMD_..., handler)` where it is wired (autopilot/cli.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Protocol

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.command_checks import (
    interval_problem,
    neu_to_enu,
    trajectory_problem,
    trajectory_request,
)
from autopilot.counters import Counters
from autopilot.estimation.base import Estimator
from autopilot.flight.logic import LANDED_ON_GROUND, Event, FlightLogic
from autopilot.mavlink import streams
from autopilot.mavlink.gcs import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
    GcsEndpoint,
)
from autopilot.params import AutopilotParams
from quadsil import frames, mav, px4modes

# MAV_CMD_USER_1 (31010) is quadsil's "fly a library trajectory" (docs/wire-contract.md).
MAV_CMD_USER_1 = mavlink2.MAV_CMD_USER_1
# MAV_FRAME_GLOBAL(_INT), _RELATIVE_ALT(_INT), _TERRAIN_ALT(_INT). The simulated ground is flat
# at home altitude, so terrain-relative altitudes are home-relative.
GLOBAL_FRAMES = (0, 3, 5, 6, 10, 11)
RELATIVE_ALT_FRAMES = (3, 6, 10, 11)
ARM_FORCE_MAGIC = 21196
# A retransmission (COMMAND_LONG confirmation > 0) this soon after the same command gets the
# same answer again without running it twice.
DUPLICATE_WINDOW_S = 3.0


class Vehicle(Protocol):
    """What command handlers may see and do of the autopilot (implemented by `Autopilot`)."""

    flight: FlightLogic
    estimator: Estimator
    params: AutopilotParams
    home: streams.Home | None

    def estimate_ok(self) -> bool: ...

    def estimate_reason(self) -> str: ...

    def time_boot_ms(self) -> int: ...

    def request_from_services(self, ep: GcsEndpoint, msg_id: int) -> bool: ...

    def set_home(self) -> None: ...

    def snapshot(self) -> streams.Snapshot: ...

    def offboard_alive(self) -> bool: ...

    def mission_factory(self) -> Callable[[], Any] | None: ...

    def inside_fence(self, p_enu: tuple[float, float, float]) -> bool: ...


Handler = Callable[[Vehicle, GcsEndpoint, list[float], int], tuple[int, str]]


def _result(ok_why: tuple[bool, str]) -> tuple[int, str]:
    ok, why = ok_why
    return (MAV_RESULT_ACCEPTED, "") if ok else (MAV_RESULT_DENIED, why)


def cmd_arm(v: Vehicle, ep: GcsEndpoint, p: list[float], frame: int) -> tuple[int, str]:
    force = math.isfinite(p[1]) and int(p[1]) == ARM_FORCE_MAGIC
    if p[0] == 1.0:
        ok, why = v.flight.arm(v.estimate_ok(), force, estimate_reason=v.estimate_reason())
        if ok:
            v.set_home()
        return _result((ok, why))
    if p[0] == 0.0:
        return _result(v.flight.disarm(force=force))
    return MAV_RESULT_DENIED, f"Arm/disarm denied: param1 {p[0]} is neither 0 nor 1"


def cmd_takeoff(v: Vehicle, ep: GcsEndpoint, p: list[float], frame: int) -> tuple[int, str]:
    alt_amsl = p[6]
    # PX4: at least MIS_TAKEOFF_ALT above home (set at arming), or above here if no home.
    ground_z = v.home.position_m[2] if v.home else v.estimator.state().position_m[2]
    floor = ground_z + v.flight.params.takeoff_alt_m
    if math.isnan(alt_amsl):  # MAVLink: NaN is "the default"; infinity is never meant
        return _result(v.flight.takeoff(floor))
    if math.isinf(alt_amsl):
        return MAV_RESULT_DENIED, f"Takeoff denied: altitude {alt_amsl} m"
    origin = v.estimator.origin
    if origin is None:
        return MAV_RESULT_TEMPORARILY_REJECTED, "Takeoff denied: no home altitude yet"
    z = alt_amsl - origin.alt_m
    if z > floor + 500.0:
        return MAV_RESULT_DENIED, f"Takeoff denied: altitude {alt_amsl:.1f} m AMSL absurd"
    if z < floor:
        v.flight.events.append(
            Event(mav.SEV_INFO, f"Using minimum takeoff altitude: {floor:.2f} m")
        )
        z = floor
    return _result(v.flight.takeoff(z))


def cmd_land(v: Vehicle, ep: GcsEndpoint, p: list[float], frame: int) -> tuple[int, str]:
    return _result(v.flight.land())


def cmd_rtl(v: Vehicle, ep: GcsEndpoint, p: list[float], frame: int) -> tuple[int, str]:
    if not v.flight.armed or v.flight.landed_state == LANDED_ON_GROUND:
        return MAV_RESULT_DENIED, "RTL denied: not flying"
    home = v.home.position_m[:2] if v.home is not None else (0.0, 0.0)
    v.flight.return_to_launch(home)
    return MAV_RESULT_ACCEPTED, ""


def cmd_set_mode(v: Vehicle, ep: GcsEndpoint, p: list[float], frame: int) -> tuple[int, str]:
    if not (math.isfinite(p[0]) and int(p[0]) & px4modes.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
        return MAV_RESULT_DENIED, "Mode denied: only custom (PX4) modes are supported"
    mode = px4modes.from_set_mode(p[1], p[2]) if math.isfinite(p[1] + p[2]) else None
    if mode is None:
        return MAV_RESULT_DENIED, f"Mode denied: unknown mode {p[1]:g}/{p[2]:g}"
    if mode.name == "AUTO.RTL":
        return cmd_rtl(v, ep, p, frame)
    if mode.name == "AUTO.MISSION" and (done := _nothing_to_fly(v, ep)) is not None:
        return done
    return _result(
        v.flight.set_mode(mode.name, offboard_ready=v.offboard_alive(), mission=v.mission_factory())
    )


def cmd_reposition(v: Vehicle, ep: GcsEndpoint, p: list[float], frame: int) -> tuple[int, str]:
    origin = v.estimator.origin
    if origin is None:
        return MAV_RESULT_TEMPORARILY_REJECTED, "Reposition denied: no position yet"
    if frame >= 0:  # COMMAND_INT: x, y are lat/lon in degE7 for every global frame
        if frame not in GLOBAL_FRAMES:
            return MAV_RESULT_DENIED, f"Reposition denied: frame {frame} is not global"
        lat, lon = p[4] * 1e-7, p[5] * 1e-7
    else:  # COMMAND_LONG: degrees as floats
        lat, lon = p[4], p[5]
    alt = p[6]
    if not all(math.isfinite(x) for x in (lat, lon, alt)) or abs(lat) > 90 or abs(lon) > 180:
        return MAV_RESULT_DENIED, "Reposition denied: invalid position"
    if frame in RELATIVE_ALT_FRAMES:
        alt += v.home.alt_m if v.home is not None else origin.alt_m
    n, e, d = origin.geodetic_to_ned(lat, lon, alt)
    target = frames.ned_to_enu((n, e, d))
    if not v.inside_fence(target):
        return MAV_RESULT_DENIED, "Reposition denied: outside the geofence"
    ground_z = v.home.position_m[2] if v.home is not None else 0.0
    min_alt = v.params.mission.min_alt_m
    if target[2] - ground_z < min_alt:
        return MAV_RESULT_DENIED, (
            f"Reposition denied: {target[2] - ground_z:.1f} m above home < {min_alt:g} m"
        )
    if math.isinf(p[3]):
        return MAV_RESULT_DENIED, f"Reposition denied: yaw {p[3]}"
    yaw = None
    if math.isfinite(p[3]):
        yaw = frames.euler_ned_to_internal((0.0, 0.0, p[3]))[2]  # param4: yaw, rad (PX4)
    return _result(v.flight.goto(target, yaw))


def cmd_message_interval(
    v: Vehicle, ep: GcsEndpoint, p: list[float], frame: int
) -> tuple[int, str]:
    if not (math.isfinite(p[0]) and math.isfinite(p[1])):
        return MAV_RESULT_DENIED, "Message interval denied: non-finite"
    why = interval_problem(p[1])
    if why:
        return MAV_RESULT_DENIED, f"Message interval denied: {why}"
    if ep.set_interval(int(p[0]), p[1]):
        return MAV_RESULT_ACCEPTED, ""
    return MAV_RESULT_DENIED, f"Message interval denied: message {int(p[0])} not streamed"


def cmd_request_message(v: Vehicle, ep: GcsEndpoint, p: list[float], frame: int) -> tuple[int, str]:
    if not math.isfinite(p[0]):
        return MAV_RESULT_DENIED, f"Request denied: message id {p[0]}"
    if v.request_from_services(ep, int(p[0])):
        return MAV_RESULT_ACCEPTED, ""
    if ep.request(int(p[0]), v.snapshot()):
        return MAV_RESULT_ACCEPTED, ""
    return MAV_RESULT_DENIED, f"Request denied: message {int(p[0])} not available"


def cmd_capabilities(v: Vehicle, ep: GcsEndpoint, p: list[float], frame: int) -> tuple[int, str]:
    ep.request(streams.MSG_IDS["AUTOPILOT_VERSION"], v.snapshot())
    return MAV_RESULT_ACCEPTED, ""


def cmd_mission_start(v: Vehicle, ep: GcsEndpoint, p: list[float], frame: int) -> tuple[int, str]:
    if (done := _nothing_to_fly(v, ep)) is not None:
        return done
    return _result(v.flight.set_mode("AUTO.MISSION", mission=v.mission_factory()))


def _nothing_to_fly(v: Vehicle, ep: GcsEndpoint) -> tuple[int, str] | None:
    """A mission without a position item (only DO_CHANGE_SPEED...): PX4 accepts its start and
    finishes it at once, "Mission finished, landed" (on the ground: no takeoff) or "...,
    loitering" (holding where it is); so do we. None: not such a mission (or disarmed: the
    ordinary start says why)."""
    m = v.mission_factory()
    if m is None or getattr(m, "has_position", True) or not v.flight.armed:
        return None
    if v.flight.landed_state == LANDED_ON_GROUND:
        ep.statustext(mav.SEV_INFO, "Mission finished, landed")
        return MAV_RESULT_ACCEPTED, ""
    ok, why = v.flight.set_mode("AUTO.LOITER")
    if ok:
        ep.statustext(mav.SEV_INFO, "Mission finished, loitering")
    return _result((ok, why))


def cmd_trajectory(v: Vehicle, ep: GcsEndpoint, p: list[float], frame: int) -> tuple[int, str]:
    """MAV_CMD_USER_1: fly an onboard library trajectory (docs/wire-contract.md)."""
    try:
        name, kw = trajectory_request(p)
    except ValueError as e:
        return MAV_RESULT_DENIED, f"Trajectory denied: {e}"
    origin = tuple(p[4:7])
    if any(math.isinf(x) for x in origin):  # NaN: start where the reference is
        return MAV_RESULT_DENIED, f"Trajectory denied: origin {origin}"

    def check(traj: Any) -> str | None:
        return trajectory_problem(traj, v.inside_fence)

    return _result(
        v.flight.start_trajectory(name, origin_enu=neu_to_enu(origin), check=check, **kw)
    )


HANDLERS: dict[int, Handler] = {
    mavlink2.MAV_CMD_COMPONENT_ARM_DISARM: cmd_arm,
    mavlink2.MAV_CMD_NAV_TAKEOFF: cmd_takeoff,
    mavlink2.MAV_CMD_NAV_LAND: cmd_land,
    mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH: cmd_rtl,
    mavlink2.MAV_CMD_DO_SET_MODE: cmd_set_mode,
    mavlink2.MAV_CMD_DO_REPOSITION: cmd_reposition,
    mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL: cmd_message_interval,
    mavlink2.MAV_CMD_REQUEST_MESSAGE: cmd_request_message,
    mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: cmd_capabilities,
    mavlink2.MAV_CMD_MISSION_START: cmd_mission_start,
    MAV_CMD_USER_1: cmd_trajectory,
}


class CommandService:
    """Dispatches COMMAND_LONG / COMMAND_INT addressed to us to `handlers`, acks each (to its
    sender only), says a refusal's reason, and answers a retransmission from memory."""

    def __init__(self, vehicle: Vehicle, sysid: int, counters: Counters) -> None:
        self.vehicle = vehicle
        self.sysid = sysid
        self.counters = counters
        self.handlers: dict[int, Handler] = dict(HANDLERS)
        self._recent: dict[tuple[int, int, int], tuple[list[float], int, float]] = {}

    def register(self, command: int, handler: Handler) -> None:
        """Handle MAV_CMD `command` with `handler` (replacing any earlier one)."""
        self.handlers[command] = handler

    def handle(self, ep: GcsEndpoint, msg: Any, now_wall_s: float) -> None:
        if msg.target_system not in (0, self.sysid) or msg.target_component not in (
            0,
            ep.mav.srcComponent,
        ):
            return  # another vehicle's, or another component's of ours (a camera, a gimbal)
        self.counters.commands += 1
        cmd = int(msg.command)
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        if msg.get_type() == "COMMAND_INT":
            p += [msg.x, msg.y, msg.z]
            frame = int(msg.frame)
        else:
            p += [msg.param5, msg.param6, msg.param7]
            frame = -1
        key = (msg.get_srcSystem(), msg.get_srcComponent(), cmd)
        if msg.get_type() == "COMMAND_LONG" and msg.confirmation > 0:
            prev = self._recent.get(key)
            if prev is not None and prev[0] == p and now_wall_s - prev[2] < DUPLICATE_WINDOW_S:
                self.counters.duplicate_commands += 1
                ep.ack(msg, cmd, prev[1])
                return
        handler = self.handlers.get(cmd)
        if handler is None:
            ep.ack(msg, cmd, MAV_RESULT_UNSUPPORTED)
            self.counters.rejected_commands += 1
            return
        try:
            result, why = handler(self.vehicle, ep, p, frame)
        except (ValueError, TypeError, OverflowError) as e:
            result, why = MAV_RESULT_FAILED, f"command {cmd} failed: {e}"
        self._recent[key] = (p, result, now_wall_s)
        ep.ack(msg, cmd, result)
        if result != MAV_RESULT_ACCEPTED:
            self.counters.rejected_commands += 1
            if why:
                ep.statustext(mav.SEV_WARNING, why)
                print(f"autopilot: {why}", flush=True)  # PX4's console says it too
