"""PX4 flies a reference offboard, in lockstep: the part shared by the e2e test
(tests/e2e/test_px4_offboard.py) and `make compare` (experiments/compare_px4.py).

`take_off` arms PX4 in TAKEOFF and waits for it to hold (LOITER) at MIS_TAKEOFF_ALT.
`fly_reference` then streams SET_POSITION_TARGET_LOCAL_NED (position + velocity +
acceleration, yaw when given) on PX4's API link, one per LOCAL_POSITION_NED and evaluated at
PX4's clock (the simulation's, in lockstep), so the reference runs in simulated time however
fast the stack runs. Setpoints flow before the switch to OFFBOARD (PX4 requires it) and hold a
start point until PX4 is there; `start_at(t)` then picks the PX4 time of the reference's 0.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from experiments.px4_client import Px4Client, mavlink
from quadsil.frames import GeoOrigin

Vec3 = tuple[float, float, float]
ZERO3: Vec3 = (0.0, 0.0, 0.0)
# SET_POSITION_TARGET type_mask: use x y z, vx vy vz, ax ay az (bits 0-8 clear); bit 10
# ignores yaw, bit 11 the yaw rate
POS_VEL_ACC = 0b0000_1000_0000_0000
IGNORE_YAW = 0b0000_0100_0000_0000
MSG_GPS_GLOBAL_ORIGIN = 49
MSG_LOCAL_POSITION_NED = 32
SETPOINT_RATE_HZ = 50.0  # offboard setpoints per second of PX4's time (one per LOCAL_POSITION_NED)


@dataclass(frozen=True)
class Setpoint:
    """One offboard setpoint in PX4's local frame: NED m, m/s, m/s^2; yaw rad from north
    (None: PX4 keeps its heading)."""

    position_ned_m: Vec3
    velocity_ned_mps: Vec3 = ZERO3
    accel_ned_mps2: Vec3 = ZERO3
    yaw_ned_rad: float | None = None

    @property
    def type_mask(self) -> int:
        return POS_VEL_ACC | (IGNORE_YAW if self.yaw_ned_rad is None else 0)

    def at_rest(self) -> Setpoint:
        """The same point and heading, held still."""
        return Setpoint(self.position_ned_m, yaw_ned_rad=self.yaw_ned_rad)


@dataclass
class OffboardRun:
    """What was flown: the PX4 time (s) of the reference's time 0, (PX4 time s, reference
    time s) of every setpoint sent from then on, and PX4's own position estimate at each
    (LOCAL_POSITION_NED, m)."""

    t0_s: float
    flown: list[tuple[float, float]] = field(default_factory=list)
    estimate_ned_m: list[Vec3] = field(default_factory=list)


def take_off(c: Px4Client, timeout_s: float = 60.0) -> None:
    """Arm in TAKEOFF (retrying while PX4 still refuses: its pre-flight checks settle after
    "Ready for takeoff") and wait until it holds at MIS_TAKEOFF_ALT (LOITER)."""
    c.wait(lambda: c.sysid, 20, "PX4's heartbeat")
    c.wait(lambda: c.acks.get(mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == 0, 30,
           "arming in TAKEOFF", every=lambda: (c.set_mode("TAKEOFF"), c.arm()),
           every_s=2.0)  # fmt: skip
    c.wait(lambda: c.mode_is("TAKEOFF"), 20, "PX4 in TAKEOFF")
    c.wait(lambda: c.mode_is("LOITER"), timeout_s, "the take-off")


def local_origin(c: Px4Client, timeout_s: float = 10.0) -> GeoOrigin:
    """PX4's local-frame origin (its EKF2 origin: GPS_GLOBAL_ORIGIN, asked for with
    MAV_CMD_REQUEST_MESSAGE): where LOCAL_POSITION_NED's zero is on the globe."""
    c.last.pop("GPS_GLOBAL_ORIGIN", None)
    o = c.wait(lambda: c.last.get("GPS_GLOBAL_ORIGIN"), timeout_s, "GPS_GLOBAL_ORIGIN",
               every=lambda: c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, MSG_GPS_GLOBAL_ORIGIN),
               every_s=1.0)  # fmt: skip
    return GeoOrigin(o.latitude * 1e-7, o.longitude * 1e-7, o.altitude * 1e-3)


def fly_reference(c: Px4Client, reference: Callable[[float], Setpoint], duration_s: float,
                  hold: Setpoint | None = None, start_at: Callable[[float], float] | None = None,
                  start_tol_m: float = 0.3, timeout_s: float = 90.0,
                  rate_hz: float = SETPOINT_RATE_HZ) -> OffboardRun:  # fmt: skip
    """Stream `reference(tau)` for tau in [0, duration_s] (s of simulated time) in OFFBOARD,
    at `rate_hz` of PX4's time (LOCAL_POSITION_NED asked for at that rate, so the setpoint
    rate is this one and not whatever PX4's stream defaults are).

    Until the reference starts, the setpoint is `hold` (default: the reference's start point,
    at rest); once PX4 is within `start_tol_m` of it, tau = 0 falls at PX4 time
    `start_at(t_now)` (default t_now). PX4 is left in OFFBOARD holding the reference's end
    (the caller lands or stops it). timeout_s: wall budget of each wait."""
    hold = hold or reference(0.0).at_rest()
    run = OffboardRun(math.inf)

    def stream(msg) -> None:
        if msg.get_type() != "LOCAL_POSITION_NED":
            return
        t = msg.time_boot_ms * 1e-3
        tau = None if t < run.t0_s else min(duration_s, t - run.t0_s)
        sp = hold if tau is None else reference(tau)
        yaw = 0.0 if sp.yaw_ned_rad is None else sp.yaw_ned_rad
        c.m.mav.set_position_target_local_ned_send(
            msg.time_boot_ms, c.sysid, 1, mavlink.MAV_FRAME_LOCAL_NED, sp.type_mask,
            *sp.position_ned_m, *sp.velocity_ned_mps, *sp.accel_ned_mps2, yaw, 0.0,
        )  # fmt: skip
        if tau is not None:
            run.flown.append((t, tau))
            run.estimate_ned_m.append((msg.x, msg.y, msg.z))

    c.request_interval(MSG_LOCAL_POSITION_NED, rate_hz)
    c.on_message = stream
    try:
        c.wait(lambda: c.mode_is("OFFBOARD"), 20, "OFFBOARD",
               every=lambda: c.set_mode("OFFBOARD"), every_s=1.0)  # fmt: skip

        def at_start() -> bool:
            p = c.ned()
            return bool(p and math.dist(p, hold.position_ned_m) < start_tol_m)

        c.wait(at_start, timeout_s, "the reference's start point")
        now = c.last["LOCAL_POSITION_NED"].time_boot_ms * 1e-3
        run.t0_s = start_at(now) if start_at is not None else now
        c.wait(lambda: run.flown and run.flown[-1][1] >= duration_s, timeout_s,
               f"the {duration_s:g} s reference")  # fmt: skip
    finally:
        c.on_message = None
    return run
