"""The plant's side of the full-scale check (docs/wire-contract.md, "Full scale").

The autopilot normalises thrust and moments by ITS limits, the plant by its vehicle file's;
when the two differ, every command means a different force on the two sides. An autopilot
that says its full scale (NAMED_VALUE_FLOAT THR_FULL_N / MOM_FULL) is checked against the
vehicle here, and a mismatch stops the plant with a message naming both values and the keys
to change. Any other message passes unchecked; a peer that never says is not checked.
"""

from __future__ import annotations

from typing import Any

from quadsil import wire
from simplant.hil.parsing import mavlink

MSG_NAMED_VALUE_FLOAT = mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT


class FullScaleMismatch(RuntimeError):
    """The autopilot's full scale is not the vehicle's: the pair must not fly."""


def check_full_scale(msg: Any, vehicle: Any) -> bool:
    """Raise FullScaleMismatch if `msg` announces a full scale other than `vehicle`'s
    (thrust_max_n, moment_max). True when `msg` was such an announcement that agreed."""
    if msg.get_msgId() != MSG_NAMED_VALUE_FLOAT or vehicle is None:
        return False
    raw = msg.name
    name = (raw if isinstance(raw, str) else raw.decode(errors="replace")).rstrip("\x00")
    configured = {
        wire.FULL_THRUST_NAME: getattr(vehicle, "thrust_max_n", wire.THRUST_MAX_N),
        wire.FULL_MOMENT_NAME: getattr(vehicle, "moment_max", wire.MOMENT_MAX),
    }.get(name)
    if configured is None:
        return False
    why = wire.full_scale_mismatch(name, float(msg.value), configured)
    if why:
        raise FullScaleMismatch(f"{why} (vehicle {getattr(vehicle, 'name', '?')})")
    return True
