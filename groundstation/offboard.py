"""Offboard: stream SET_POSITION_TARGET_LOCAL_NED setpoints, then switch to OFFBOARD
(ArduPilot: GUIDED, which flies the same message).

PX4's rule: the setpoint stream must be alive (>= 2 Hz) before the switch and all along; on
loss the vehicle holds. Setpoints come from a file or stdin, one a line:
`north east up [yaw_deg] [hold_s]` (metres from home, Z up; each held for hold_s wall seconds,
default --hold). When the list is done the vehicle is put back in its hold mode (PX4:
AUTO.LOITER; ArduPilot: GUIDED, holding the last setpoint).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from groundstation import commands, dialects
from groundstation.link import UsageError, VehicleLink

MAV_FRAME_LOCAL_NED = 1
# type_mask: use position (and yaw when given); ignore velocity, acceleration, yaw rate
IGNORE_VEL = 0b111 << 3
IGNORE_ACC = 0b111 << 6
IGNORE_YAW = 1 << 10
IGNORE_YAW_RATE = 1 << 11


@dataclass
class Setpoint:
    north_m: float
    east_m: float
    up_m: float
    yaw_deg: float | None = None
    hold_s: float | None = None


def parse_setpoints(lines: Iterable[str], source: str = "<stdin>") -> list[Setpoint]:
    out = []
    for i, raw in enumerate(lines, 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.replace(",", " ").split()
        if not 3 <= len(parts) <= 5:
            raise UsageError(f"{source}:{i}: expected 'north east up [yaw_deg] [hold_s]'")
        try:
            v = [float(p) for p in parts]
        except ValueError:
            raise UsageError(f"{source}:{i}: not a number in {raw.strip()!r}") from None
        if not all(math.isfinite(x) for x in v):
            raise UsageError(f"{source}:{i}: values must be finite")
        out.append(
            Setpoint(v[0], v[1], v[2], v[3] if len(v) > 3 else None, v[4] if len(v) > 4 else None)
        )
    if not out:
        raise UsageError(f"{source}: no setpoints")
    return out


def send_setpoint(
    link: VehicleLink, sp: Setpoint, time_boot_ms: int, home_ned: tuple = (0.0, 0.0, 0.0)
) -> None:
    """One setpoint from home-relative N/E/U; home_ned: home in the vehicle's local frame
    (HOME_POSITION x, y, z: PX4's local origin is where its estimator started, not home)."""
    p = (home_ned[0] + sp.north_m, home_ned[1] + sp.east_m, home_ned[2] - sp.up_m)
    yaw = None if sp.yaw_deg is None else math.radians(sp.yaw_deg)
    send_target_local_ned(link, time_boot_ms, p, None, None, yaw)


def send_target_local_ned(
    link: VehicleLink,
    time_boot_ms: int,
    pos_ned_m: tuple,
    vel_ned_mps: tuple | None = None,
    acc_ned_mps2: tuple | None = None,
    yaw_rad: float | None = None,
) -> None:
    """SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED); None fields are masked out."""
    mask = IGNORE_YAW_RATE
    if vel_ned_mps is None:
        mask |= IGNORE_VEL
    if acc_ned_mps2 is None:
        mask |= IGNORE_ACC
    if yaw_rad is None:
        mask |= IGNORE_YAW
    v = vel_ned_mps or (0.0, 0.0, 0.0)
    a = acc_ned_mps2 or (0.0, 0.0, 0.0)
    link.mav.set_position_target_local_ned_send(
        time_boot_ms & 0xFFFFFFFF,
        link.target_system,
        link.target_component,
        MAV_FRAME_LOCAL_NED,
        mask,
        *pos_ned_m,
        *v,
        *a,
        0.0 if yaw_rad is None else yaw_rad,
        0.0,
    )


def fly(
    link: VehicleLink,
    setpoints: list[Setpoint],
    hold_s: float = 5.0,
    rate_hz: float = 10.0,
    on_setpoint: Callable[[int, Setpoint], None] | None = None,
    finish_mode: str | None = None,
) -> None:
    """Stream for 1 s, switch to OFFBOARD, fly the list, then switch to finish_mode. The
    stream runs from every wait on the link, so it stays alive through the mode change."""
    if rate_hz < 2.0:
        raise UsageError("offboard stream rate must be at least 2 Hz")
    t0 = time.monotonic()
    current = [setpoints[0]]
    home_ned = commands.home_local_ned(link)
    d = dialects.of(link)

    def tick() -> None:
        send_setpoint(link, current[0], int((time.monotonic() - t0) * 1000), home_ned)

    job = link.add_periodic(1.0 / rate_hz, tick)
    try:
        link.drain(1.0)
        commands.set_mode(link, d.setpoint_mode)
        for i, sp in enumerate(setpoints):
            current[0] = sp
            if on_setpoint:
                on_setpoint(i, sp)
            link.drain(sp.hold_s if sp.hold_s is not None else hold_s)
        commands.set_mode(link, finish_mode or d.hold_mode)
    finally:
        link.remove_periodic(job)
