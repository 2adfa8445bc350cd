"""Which autopilot is on the other end, and how to say things in its dialect.

gs recognises the vehicle from HEARTBEAT.autopilot (docs/groundstation.md, "Dialects"):
- MAV_AUTOPILOT_PX4 (12): PX4, and quadsil's autopilot, which speaks PX4's dialect and adds
  MAV_CMD_USER_1 (its onboard trajectory library). Modes: `quadsil.px4modes`.
- MAV_AUTOPILOT_ARDUPILOTMEGA (3): ArduPilot (Copter): its own mode numbers in custom_mode,
  takeoff in GUIDED with a relative altitude, position targets in GUIDED, parameters C-cast
  (an integer parameter's value travels as that number in the float), and no telemetry until
  a ground station asks for it (REQUEST_DATA_STREAM, as MAVProxy does).
Any other autopilot: `UnknownDialect` (exit 2) for every command that needs one.

A `Dialect` is data plus two small functions (mode decode / encode); the commands in
`groundstation.commands` ask it what to send instead of branching on the autopilot.
Mode names are the vehicle's own (PX4: "AUTO.LOITER", ArduPilot: "GUIDED"); the aliases
people type (`hold`, `land`, `rtl`, `mission`, `offboard`) and PX4's names map to the
nearest ArduPilot mode, and a mode a vehicle does not have is `Unsupported` (exit 2).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from groundstation.link import UsageError
from quadsil import px4modes

MAV_AUTOPILOT_GENERIC = 0
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_DATA_STREAM_ALL = 0

# ArduPilot telemetry rate gs asks for (every stream group), Hz of the vehicle's clock.
ARDUPILOT_STREAM_HZ = 5


class UnknownDialect(UsageError):
    """The vehicle's HEARTBEAT.autopilot is not one gs speaks (exit 2)."""


class Unsupported(UsageError):
    """A command or mode the vehicle cannot do (exit 2, with the reason)."""


# ArduCopter's flight modes (ArduCopter/mode.h, Mode::Number).
ARDUCOPTER_MODES: dict[str, int] = {
    "STABILIZE": 0,
    "ACRO": 1,
    "ALT_HOLD": 2,
    "AUTO": 3,
    "GUIDED": 4,
    "LOITER": 5,
    "RTL": 6,
    "CIRCLE": 7,
    "LAND": 9,
    "DRIFT": 11,
    "SPORT": 13,
    "FLIP": 14,
    "AUTOTUNE": 15,
    "POSHOLD": 16,
    "BRAKE": 17,
    "THROW": 18,
    "AVOID_ADSB": 19,
    "GUIDED_NOGPS": 20,
    "SMART_RTL": 21,
    "FLOWHOLD": 22,
    "FOLLOW": 23,
    "ZIGZAG": 24,
    "SYSTEMID": 25,
    "AUTOROTATE": 26,
    "AUTO_RTL": 27,
}
_ARDU_BY_NUMBER = {v: k for k, v in ARDUCOPTER_MODES.items()}

# What a PX4 name or a common alias means on ArduCopter. `hold` is GUIDED, not LOITER:
# ArduPilot's LOITER takes its climb rate from the pilot's throttle stick, which a ground
# station without RC does not hold at mid; GUIDED holds where the vehicle is.
_ARDU_ALIASES = {
    "HOLD": "GUIDED",
    "AUTO.LOITER": "GUIDED",
    "OFFBOARD": "GUIDED",
    "AUTO.LAND": "LAND",
    "AUTO.RTL": "RTL",
    "AUTO.MISSION": "AUTO",
    "MISSION": "AUTO",
    "POSCTL": "POSHOLD",
    "POSITION": "POSHOLD",
    "ALTCTL": "ALT_HOLD",
    "STABILIZED": "STABILIZE",
    "MANUAL": "STABILIZE",
}
_ARDU_NONE = {
    "AUTO.TRAJECTORY": "the onboard trajectory library is quadsil's (gs trajectory streams "
    "it as GUIDED setpoints instead)",
    "TRAJECTORY": "the onboard trajectory library is quadsil's (gs trajectory streams it "
    "as GUIDED setpoints instead)",
    "AUTO.TAKEOFF": "ArduCopter takes off in GUIDED (gs takeoff does that)",
    "TAKEOFF": "ArduCopter takes off in GUIDED (gs takeoff does that)",
    "AUTO.READY": "ArduCopter has no such mode",
}


@dataclass(frozen=True)
class Dialect:
    """How one autopilot family is spoken to. Mode names are that autopilot's own."""

    name: str
    autopilot: int
    decode_mode: Callable[[int], str | None]  # HEARTBEAT.custom_mode -> name
    lookup_mode: Callable[[str], tuple[str, list[float]]]  # name -> (name, DO_SET_MODE p1..p3)
    hold_mode: str  # where gs leaves a vehicle after a trajectory / offboard list
    setpoint_mode: str  # the mode that flies SET_POSITION_TARGET_LOCAL_NED
    takeoff_amsl: bool  # NAV_TAKEOFF param7: AMSL (PX4) or relative to home (ArduPilot)
    default_takeoff_alt_m: float | None  # None: the vehicle's own default (MIS_TAKEOFF_ALT)
    arm_mode: str | None  # the mode to be in before arming for a takeoff (None: any)
    may_have_onboard_trajectory: bool  # try MAV_CMD_USER_1 before streaming
    param_bytewise: bool  # integer parameters bytewise in PARAM_VALUE.param_value
    request_streams: bool  # ask for telemetry on connect
    cannot: dict[str, str] = field(default_factory=dict)  # gs command -> why not


def _px4_lookup(name: str) -> tuple[str, list[float]]:
    try:
        m = px4modes.lookup(name)
    except KeyError as e:
        raise Unsupported(f"PX4: {e.args[0]}") from None
    return m.name, [MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, m.main, m.sub]


def _px4_decode(custom_mode: int) -> str | None:
    m = px4modes.decode(custom_mode)
    return m.name if m is not None else None


def _ardu_lookup(name: str) -> tuple[str, list[float]]:
    key = name.upper()
    if key in _ARDU_NONE:
        raise Unsupported(f"ArduPilot has no mode {name!r}: {_ARDU_NONE[key]}")
    key = _ARDU_ALIASES.get(key, key)
    if key not in ARDUCOPTER_MODES:
        raise Unsupported(
            f"ArduPilot has no mode {name!r}; known: {', '.join(ARDUCOPTER_MODES)} "
            "(and hold, land, rtl, mission, offboard)"
        )
    return key, [MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUCOPTER_MODES[key], 0]


PX4 = Dialect(
    name="PX4",
    autopilot=MAV_AUTOPILOT_PX4,
    decode_mode=_px4_decode,
    lookup_mode=_px4_lookup,
    hold_mode="AUTO.LOITER",
    setpoint_mode="OFFBOARD",
    takeoff_amsl=True,
    default_takeoff_alt_m=None,
    arm_mode=None,
    may_have_onboard_trajectory=True,
    param_bytewise=True,
    request_streams=False,
)

ARDUPILOT = Dialect(
    name="ArduPilot",
    autopilot=MAV_AUTOPILOT_ARDUPILOTMEGA,
    decode_mode=_ARDU_BY_NUMBER.get,
    lookup_mode=_ardu_lookup,
    hold_mode="GUIDED",
    setpoint_mode="GUIDED",
    takeoff_amsl=False,
    # ArduCopter's NAV_TAKEOFF needs an altitude: PX4's MIS_TAKEOFF_ALT default, so a bare
    # `gs takeoff` climbs the same on both.
    default_takeoff_alt_m=2.5,
    arm_mode="GUIDED",
    may_have_onboard_trajectory=False,
    param_bytewise=False,
    request_streams=True,
    cannot={
        "formation": "gs formation starts quadsil's onboard trajectories (MAV_CMD_USER_1)",
    },
)

DIALECTS = {d.autopilot: d for d in (PX4, ARDUPILOT)}

_AUTOPILOT_NAMES = {
    0: "GENERIC",
    1: "RESERVED",
    2: "SLUGS",
    3: "ARDUPILOTMEGA",
    4: "OPENPILOT",
    5: "GENERIC_WAYPOINTS_ONLY",
    6: "GENERIC_WAYPOINTS_AND_SIMPLE_NAVIGATION_ONLY",
    7: "GENERIC_MISSION_FULL",
    8: "INVALID",
    9: "PPZ",
    10: "UDB",
    11: "FP",
    12: "PX4",
    13: "SMACCMPILOT",
    14: "AUTOQUAD",
    15: "ARMAZILA",
    16: "AEROB",
    17: "ASLUAV",
    18: "SMARTAP",
    19: "AIRRAILS",
    20: "REFLEX",
}


def autopilot_name(autopilot: int) -> str:
    return "MAV_AUTOPILOT_" + _AUTOPILOT_NAMES.get(autopilot, str(autopilot))


def for_autopilot(autopilot: int) -> Dialect:
    """The dialect of HEARTBEAT.autopilot; UnknownDialect (exit 2) for any other."""
    d = DIALECTS.get(autopilot)
    if d is None:
        known = ", ".join(f"{x.name} ({autopilot_name(x.autopilot)})" for x in DIALECTS.values())
        raise UnknownDialect(
            f"the vehicle reports {autopilot_name(autopilot)}: a dialect gs does not speak "
            f"(known: {known})"
        )
    return d


def of(link) -> Dialect:
    """The dialect of the vehicle on `link` (from its last HEARTBEAT)."""
    hb = link.last.get("HEARTBEAT")
    if hb is None:
        hb = link.wait_heartbeat()
    return for_autopilot(hb.autopilot)


def mode_name(hb) -> str:
    """A HEARTBEAT's mode in its autopilot's own names ("custom 0x..." when unknown)."""
    d = DIALECTS.get(getattr(hb, "autopilot", MAV_AUTOPILOT_PX4))  # PX4: quadsil's own
    name = d.decode_mode(hb.custom_mode) if d is not None else None
    return name if name is not None else f"custom 0x{hb.custom_mode:08x}"


def require(d: Dialect, command: str) -> None:
    """Unsupported (exit 2) when `command` cannot apply to this dialect's vehicles."""
    why = d.cannot.get(command)
    if why is not None:
        raise Unsupported(f"{d.name} vehicle: gs {command} does not apply: {why}")


def check_mode_name(name: str) -> None:
    """UsageError (exit 2, before any link is opened) for a name no dialect has."""
    errors = []
    for d in DIALECTS.values():
        try:
            d.lookup_mode(name)
            return
        except Unsupported as e:
            errors.append(str(e))
    raise UsageError("; ".join(errors))


def on_connect(link, hb) -> None:
    """What a dialect needs once per link: ArduPilot sends no telemetry until asked."""
    d = DIALECTS.get(hb.autopilot)
    if d is None:
        return
    link.param_bytewise = d.param_bytewise
    if d.request_streams:
        link.mav.request_data_stream_send(
            link.target_system, link.target_component, MAV_DATA_STREAM_ALL,
            ARDUPILOT_STREAM_HZ, 1,
        )  # fmt: skip
