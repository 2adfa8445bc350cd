"""Trajectories flown from the ground station: setpoints streamed at a fixed rate.

A vehicle without quadsil's onboard trajectory command (MAV_CMD_USER_1: real PX4, ArduPilot)
flies `gs trajectory NAME` as a stream of SET_POSITION_TARGET_LOCAL_NED (position, velocity
and acceleration feed-forward) in its setpoint mode (PX4: OFFBOARD, ArduPilot: GUIDED).

The shapes are the onboard library's (autopilot/trajectory/shapes.py, same defaults and the
same MAV_CMD_USER_1 parameters: size, rate, duration, origin), written here in world ENU as
there and sent in local NED through `quadsil.frames`. gs cannot import the autopilot (the
programs meet only on the wire), so the closed forms are repeated, small and pure.

Timing: the stream goes out at a fixed wall-clock rate (a link to the outside world, as a
GCS's offboard stream), but the plan is sampled on the vehicle's own clock (the latest
`time_boot_ms` it sent, LOCAL_POSITION_NED / ATTITUDE / GLOBAL_POSITION_INT), so a vehicle
that runs faster than real time (PX4_SIM_SPEED_FACTOR, ArduPilot --speedup, quadsil's
lockstep) flies the same trajectory, with velocities that match its positions; and the
stream rate is STREAM_HZ of the vehicle's time (measured against the wall clock before the
start, at most MAX_WALL_HZ), so a fast vehicle gets as many setpoints per simulated second
as a real-time one. A lead-in of LEAD_S or more (minimum-jerk, at most
LEAD_SPEED_MPS at its peak) flies from where the vehicle is to the shape's start point; then
the shape runs for its duration; then the end point is held for HOLD_END_S and the vehicle
is put in its dialect's hold mode.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from quadsil.frames import enu_to_ned

Vec3 = tuple[float, float, float]

STREAM_HZ = 20.0  # per second of vehicle time; PX4 needs >= 2 Hz in OFFBOARD
MAX_WALL_HZ = 200.0  # what one Python loop sends without starving its receive side
LEAD_S = 2.0
LEAD_SPEED_MPS = 1.0
HOLD_END_S = 1.0

# The onboard library's defaults (autopilot/trajectory/shapes.py).
DEFAULTS = {
    "circle": {"size": 1.0, "rate": 0.5, "duration": 20.0},
    "helix": {"size": 1.0, "rate": 0.5, "duration": 20.0},
    "figure8": {"size": 1.0, "rate": 0.5, "duration": 2.0 * math.pi / 0.5},
    "paper": {"size": None, "rate": None, "duration": 20.0},
    "hover": {"size": None, "rate": None, "duration": 10.0},
}
HELIX_CLIMB_MPS = 0.1
CLOCK_MESSAGES = ("LOCAL_POSITION_NED", "ATTITUDE", "GLOBAL_POSITION_INT")


@dataclass(frozen=True)
class Sample:
    """One setpoint, world ENU offsets from the origin (m, m/s, m/s^2)."""

    p: Vec3
    v: Vec3 = (0.0, 0.0, 0.0)
    a: Vec3 = (0.0, 0.0, 0.0)


def shape(name: str, size: float | None, rate: float | None) -> Callable[[float], Sample]:
    """The library shape `name` as t -> Sample (ENU, about the origin), with its defaults."""
    d = DEFAULTS[name]
    r = float(size if size is not None else d["size"] or 0.0)
    w = float(rate if rate is not None else d["rate"] or 0.0)
    if name in ("circle", "helix"):
        climb = HELIX_CLIMB_MPS if name == "helix" else 0.0

        def f(t: float) -> Sample:
            c, s = math.cos(w * t), math.sin(w * t)
            return Sample(
                (r * c, r * s, climb * t),
                (-r * w * s, r * w * c, climb),
                (-r * w * w * c, -r * w * w * s, 0.0),
            )

        return f
    if name == "figure8":
        b = 0.5 * r  # the onboard library sets b_m = a_m from one size

        def f8(t: float) -> Sample:
            s1, c1 = math.sin(w * t), math.cos(w * t)
            s2, c2 = math.sin(2 * w * t), math.cos(2 * w * t)
            return Sample(
                (r * s1, b * s2, 0.0),
                (r * w * c1, 2 * b * w * c2, 0.0),
                (-r * w * w * s1, -4 * b * w * w * s2, 0.0),
            )

        return f8
    if name == "paper":

        def fp(t: float) -> Sample:
            s, c = math.sin(t), math.cos(t)
            return Sample((s, c, -0.3 * t), (c, -s, -0.3), (-s, -c, 0.0))

        return fp
    return lambda t: Sample((0.0, 0.0, 0.0))  # hover


def min_jerk(tau: float) -> tuple[float, float, float]:
    """s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 on [0, 1] and its first two derivatives."""
    tau = min(1.0, max(0.0, tau))
    t2 = tau * tau
    return (
        t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2),
        t2 * (30.0 - 60.0 * tau + 30.0 * t2),
        tau * (60.0 - 180.0 * tau + 120.0 * t2),
    )


@dataclass
class Plan:
    """Lead-in from `start_ned` to the shape's start, the shape about `origin_ned`, then hold.
    All positions local NED (m)."""

    f: Callable[[float], Sample]
    duration_s: float
    origin_ned: Vec3
    start_ned: Vec3
    lead_s: float

    @classmethod
    def make(
        cls, f: Callable[[float], Sample], duration_s: float, origin_ned: Vec3, start_ned: Vec3
    ) -> Plan:
        p0 = _add(origin_ned, enu_to_ned(f(0.0).p))
        dist = math.dist(p0, start_ned)
        lead = max(LEAD_S, 1.875 * dist / LEAD_SPEED_MPS)  # min-jerk peak speed 1.875 d / T
        return cls(f, duration_s, origin_ned, start_ned, lead)

    @property
    def total_s(self) -> float:
        return self.lead_s + self.duration_s

    def progress(self, t_s: float) -> float:
        return min(1.0, max(0.0, (t_s - self.lead_s) / self.duration_s))

    def at(self, t_s: float) -> tuple[Vec3, Vec3, Vec3]:
        """(position, velocity, acceleration) in local NED at t_s after the stream began."""
        if t_s < self.lead_s:
            p1 = _add(self.origin_ned, enu_to_ned(self.f(0.0).p))
            s, s1, s2 = min_jerk(t_s / self.lead_s)
            d = tuple(p1[i] - self.start_ned[i] for i in range(3))
            T = self.lead_s
            return (
                tuple(self.start_ned[i] + s * d[i] for i in range(3)),  # type: ignore[return-value]
                tuple(s1 / T * d[i] for i in range(3)),
                tuple(s2 / T**2 * d[i] for i in range(3)),
            )
        t = min(t_s - self.lead_s, self.duration_s)
        smp = self.f(t)
        p = _add(self.origin_ned, enu_to_ned(smp.p))
        if t_s - self.lead_s >= self.duration_s:
            return p, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)  # the end point, at rest
        return p, enu_to_ned(smp.v), enu_to_ned(smp.a)


def _add(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


class Streamer:
    """Sends `plan` on `link` from every wait on it (a periodic job), wall-clock timed."""

    def __init__(self, link, plan: Plan, yaw_rad: float | None, rate_hz: float = STREAM_HZ):
        from groundstation import offboard

        self.link, self.plan, self.yaw_rad = link, plan, yaw_rad
        self.t0: float | None = None  # the plan's clock: holds the start until started
        self.vehicle_ms: int | None = None  # the vehicle's latest time_boot_ms
        self._first: tuple[float, int] | None = None  # (wall, vehicle ms) of the first time
        self.errors_m: list[float] = []  # |setpoint - LOCAL_POSITION_NED| during the shape
        self.rate_hz = rate_hz
        self._send = offboard.send_target_local_ned
        link.listeners.append(self._clock)
        self.job = link.add_periodic(1.0 / rate_hz, self.tick)

    def _clock(self, msg) -> None:
        if msg.get_type() in CLOCK_MESSAGES:
            self.vehicle_ms = int(msg.time_boot_ms)
            if msg.get_type() == "LOCAL_POSITION_NED" and self.t0 is not None:
                t = self.elapsed_s()
                if self.plan.lead_s <= t <= self.plan.total_s:
                    self.errors_m.append(math.dist(self.plan.at(t)[0], (msg.x, msg.y, msg.z)))
            if self._first is None:
                self._first = (time.monotonic(), self.vehicle_ms)

    def speed_factor(self) -> float:
        """Vehicle seconds per wall second since the first time it sent (1 until known)."""
        if self._first is None or self.vehicle_ms is None:
            return 1.0
        dt = time.monotonic() - self._first[0]
        if dt < 0.2:
            return 1.0
        return max(0.1, (self.vehicle_ms - self._first[1]) / 1000.0 / dt)

    def now_s(self) -> float:
        """The vehicle's clock, s (the wall clock until it has sent a time)."""
        return time.monotonic() if self.vehicle_ms is None else self.vehicle_ms / 1000.0

    def elapsed_s(self) -> float:
        return 0.0 if self.t0 is None else max(0.0, self.now_s() - self.t0)

    def tick(self) -> None:
        t = self.elapsed_s()
        p, v, a = self.plan.at(t)
        self._send(self.link, int(t * 1000), p, v, a, self.yaw_rad)

    def start_clock(self) -> None:
        """t = 0 now. Until then the stream holds the start point (PX4 wants a live stream
        before the switch to OFFBOARD; the lead-in begins once the vehicle follows)."""
        self.t0 = self.now_s()
        wall_hz = min(MAX_WALL_HZ, self.rate_hz * self.speed_factor())
        self.job[0] = 1.0 / max(self.rate_hz, wall_hz)

    def tracking(self) -> dict[str, float] | None:
        """Position error along the shape (m): p50, p95, max, samples; None without any."""
        e = sorted(self.errors_m)
        if not e:
            return None
        n = len(e)
        return {"p50_m": e[n // 2], "p95_m": e[min(n - 1, int(0.95 * n))], "max_m": e[-1], "n": n}

    def stop(self) -> None:
        self.link.remove_periodic(self.job)
        if self._clock in self.link.listeners:
            self.link.listeners.remove(self._clock)
