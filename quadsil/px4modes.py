"""PX4's flight-mode encoding in HEARTBEAT.custom_mode, in one place.

custom_mode = (sub_mode << 24) | (main_mode << 16), as px4_custom_mode.h defines it. Both the
autopilot (to report its mode) and the ground station (to request one with
MAV_CMD_DO_SET_MODE: param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = main, param3 = sub)
use this table, so `gs mode NAME` works with a real PX4 as well as with quadsil's autopilot.
"""

from __future__ import annotations

from dataclasses import dataclass

MAIN_MANUAL = 1
MAIN_ALTCTL = 2
MAIN_POSCTL = 3
MAIN_AUTO = 4
MAIN_ACRO = 5
MAIN_OFFBOARD = 6
MAIN_STABILIZED = 7

SUB_AUTO_READY = 1
SUB_AUTO_TAKEOFF = 2
SUB_AUTO_LOITER = 3
SUB_AUTO_MISSION = 4
SUB_AUTO_RTL = 5
SUB_AUTO_LAND = 6
# quadsil extension: the onboard trajectory library. PX4 leaves sub modes above its own unused;
# a PX4 ground station shows it as an unknown AUTO sub mode.
SUB_AUTO_TRAJECTORY = 32

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1


@dataclass(frozen=True)
class Px4Mode:
    name: str  # the name PX4/QGroundControl use, e.g. "AUTO.LOITER"
    main: int
    sub: int = 0

    @property
    def custom_mode(self) -> int:
        return (self.sub << 24) | (self.main << 16)


MODES: dict[str, Px4Mode] = {
    m.name: m
    for m in (
        Px4Mode("MANUAL", MAIN_MANUAL),
        Px4Mode("ALTCTL", MAIN_ALTCTL),
        Px4Mode("POSCTL", MAIN_POSCTL),
        Px4Mode("OFFBOARD", MAIN_OFFBOARD),
        Px4Mode("STABILIZED", MAIN_STABILIZED),
        Px4Mode("AUTO.READY", MAIN_AUTO, SUB_AUTO_READY),
        Px4Mode("AUTO.TAKEOFF", MAIN_AUTO, SUB_AUTO_TAKEOFF),
        Px4Mode("AUTO.LOITER", MAIN_AUTO, SUB_AUTO_LOITER),
        Px4Mode("AUTO.MISSION", MAIN_AUTO, SUB_AUTO_MISSION),
        Px4Mode("AUTO.RTL", MAIN_AUTO, SUB_AUTO_RTL),
        Px4Mode("AUTO.LAND", MAIN_AUTO, SUB_AUTO_LAND),
        Px4Mode("AUTO.TRAJECTORY", MAIN_AUTO, SUB_AUTO_TRAJECTORY),
    )
}

# Short names people type (`gs mode hold`), mapped to PX4 names.
ALIASES = {
    "manual": "MANUAL",
    "altctl": "ALTCTL",
    "posctl": "POSCTL",
    "position": "POSCTL",
    "offboard": "OFFBOARD",
    "takeoff": "AUTO.TAKEOFF",
    "hold": "AUTO.LOITER",
    "loiter": "AUTO.LOITER",
    "mission": "AUTO.MISSION",
    "rtl": "AUTO.RTL",
    "land": "AUTO.LAND",
    "trajectory": "AUTO.TRAJECTORY",
}


def lookup(name: str) -> Px4Mode:
    """A mode by PX4 name or alias (case-insensitive); KeyError with the choices otherwise."""
    key = ALIASES.get(name.lower(), name.upper())
    try:
        return MODES[key]
    except KeyError:
        raise KeyError(f"unknown mode {name!r}; known: {', '.join(MODES)}") from None


def decode(custom_mode: int) -> Px4Mode | None:
    """HEARTBEAT.custom_mode -> the mode, or None if it is not one we know."""
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    for m in MODES.values():
        if m.main == main and (m.sub == sub or (m.main != MAIN_AUTO and sub == 0)):
            return m
    return None


def from_set_mode(param2: float, param3: float) -> Px4Mode | None:
    """MAV_CMD_DO_SET_MODE's param2 (main) and param3 (sub) -> the mode, or None."""
    try:
        main, sub = int(param2), int(param3)
    except (ValueError, OverflowError):
        return None
    if main != MAIN_AUTO:
        sub = 0
    for m in MODES.values():
        if m.main == main and m.sub == sub:
            return m
    return None
