"""Between the mission protocol server and the flight logic: builds the uploaded mission's
trajectory, and says which items were reached (MISSION_ITEM_REACHED, MISSION_CURRENT).

An item is reached when the trajectory has come to its point and the estimated position is
within NAV_ACC_RAD of it (PX4's acceptance radius), in order. One the vehicle never came that
close to counts as passed once the trajectory is at the next item's point, with a STATUSTEXT
saying how close it came (the mission is one smooth path: it does not wait at a point). The
NAV_LAND item is reached at touchdown, as PX4 reports it.

The flight logic calls `on_progress` / `on_landed` inside the control tick, before the
actuator inputs are sent: they only take notes. The messages go out in `after_tick`, after the
send (autopilot/loop.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from autopilot.flight.logic import Event
from autopilot.flight.mission import MissionTrajectory, mission_trajectory
from autopilot.mavlink.mission_server import Endpoint, MissionServer
from autopilot.params import AutopilotParams
from autopilot.types import Reference
from quadsil import mav
from quadsil.frames import Vec3

MISSION_MODES = ("AUTO.MISSION", "AUTO.LOITER", "AUTO.LAND")  # the mission's own, and its end


@dataclass(frozen=True)
class MissionStart:
    """What `MissionGlue.factory` gives FlightLogic.set_mode: call it to build the trajectory.
    `has_position` False: the plan has no position item (takeoff, waypoint or land), only DO_*
    items such as DO_CHANGE_SPEED: there is nothing to fly (autopilot.commands finishes such
    a mission at once, as PX4 does)."""

    build: Callable[[], tuple[Any, bool]]
    has_position: bool = True

    def __call__(self) -> tuple[Any, bool]:
        return self.build()


@dataclass
class Passed:
    seq: int
    closest_m: float | None  # None: reached within the radius; else how close it came


@dataclass
class Acceptance:
    """Pure: the items of one mission trajectory, reached by time and distance, in order."""

    items: list[tuple[int, float, Vec3]]  # (seq, trajectory time at its point, point ENU)
    next_i: int = 0
    closest_m: float = math.inf

    @staticmethod
    def of(run: MissionTrajectory) -> Acceptance:
        pts = run.trajectory.points_m
        seen: set[int] = set()
        items = []
        for t, s, p in zip(run.times_s, run.point_seqs, pts, strict=True):
            if s < 0 or s == run.land_seq or s in seen:
                continue  # the start point; NAV_LAND is reached at touchdown
            seen.add(s)
            items.append((s, t, p))
        return Acceptance(items)

    def update(self, t_traj_s: float, position_enu: Vec3, radius_m: float) -> list[Passed]:
        out: list[Passed] = []
        while self.next_i < len(self.items):
            seq, t_i, point = self.items[self.next_i]
            if t_traj_s < t_i:
                break  # not there yet
            d = math.dist(position_enu, point)
            self.closest_m = min(self.closest_m, d)
            later = self.items[self.next_i + 1][1] if self.next_i + 1 < len(self.items) else None
            if d <= radius_m:
                out.append(Passed(seq, None))
            elif later is not None and t_traj_s >= later:
                out.append(Passed(seq, self.closest_m))
            else:
                break
            self.next_i += 1
            self.closest_m = math.inf
        return out

    def finish(self, position_enu: Vec3) -> list[Passed]:
        """The path is over (touchdown): every item still open was passed, at its closest."""
        out = []
        for seq, _, point in self.items[self.next_i :]:
            self.closest_m = min(self.closest_m, math.dist(position_enu, point))
            out.append(Passed(seq, self.closest_m))
            self.closest_m = math.inf
        self.next_i = len(self.items)
        return out


@dataclass
class MissionGlue:
    server: MissionServer
    params: Callable[[], AutopilotParams]
    reference: Callable[[], Reference]  # the flight logic's last reference (the start)
    endpoints: Sequence[Endpoint]
    events: list[Event]  # the flight logic's STATUSTEXT queue
    run: MissionTrajectory | None = None
    _acceptance: Acceptance | None = None
    _t_traj: float = 0.0
    _landed: bool = False

    def factory(self) -> MissionStart | None:
        """For FlightLogic.set_mode("AUTO.MISSION"): builds the uploaded mission's trajectory
        from where the reference is now (None: no mission uploaded)."""
        ms = self.server
        if ms.plan is None or not ms.count:
            return None
        plan = ms.plan
        has_position = (
            plan.takeoff_seq is not None or bool(plan.points_enu) or plan.land_seq is not None
        )

        def build() -> tuple[Any, bool]:
            ref = self.reference()
            run = mission_trajectory(plan, ref.position_m, self.params(), ref.yaw_rad)
            self.run, self._acceptance, self._t_traj = run, Acceptance.of(run), 0.0
            self._landed = False
            ms.active = True
            ms.set_current(0, self.endpoints)  # a command's answer: not in the control path
            return run.trajectory, run.land_seq is not None

        return MissionStart(build, has_position)

    # --- called by the flight logic inside the tick (no I/O) --------------------------------
    def on_progress(self, t_traj_s: float) -> None:
        self._t_traj = t_traj_s

    def on_landed(self) -> None:
        self._landed = True

    # --- after the send ----------------------------------------------------------------------
    def after_tick(self, position_enu: Vec3, mode: str) -> None:
        run, acc, ms = self.run, self._acceptance, self.server
        if self._landed:
            self._landed = False
            if acc is not None and run is not None and ms.active:
                self._report(acc.update(self._t_traj, position_enu, self._radius()))
                self._report(acc.finish(position_enu))
            if run is not None and ms.active and run.land_seq is not None:
                ms.item_reached(run.land_seq, self.endpoints)
            self._stop()
            return
        if run is None or acc is None:
            return
        ended = self._t_traj >= run.trajectory.duration_s
        if mode not in MISSION_MODES or (mode != "AUTO.MISSION" and not ended):
            self._stop()  # interrupted (RTL, a reposition, offboard...): nothing more to reach
            return
        self._report(acc.update(self._t_traj, position_enu, self._radius()))

    def _radius(self) -> float:
        return self.params().mission.acceptance_radius_m

    def _report(self, passed: list[Passed]) -> None:
        for p in passed:
            if p.closest_m is not None:
                self.events.append(
                    Event(mav.SEV_WARNING, f"Mission item {p.seq} passed {p.closest_m:.2f} m off")
                )
            self.server.item_reached(p.seq, self.endpoints)
            run = self.run
            for point, do_item in run.followers if run is not None else ():
                if point == p.seq:  # a DO_* item after it (DO_CHANGE_SPEED): passed with it
                    self.server.item_reached(do_item, self.endpoints)

    def _stop(self) -> None:
        self.server.active = False
        self.run, self._acceptance = None, None
