"""Mission glue (autopilot.mission_glue): items reached by NAV_ACC_RAD in order, NAV_LAND at
touchdown, and nothing sent from inside the control tick."""

from __future__ import annotations

import math
from dataclasses import replace

from autopilot.flight.mission import MissionPlan, mission_trajectory
from autopilot.mission_glue import Acceptance, MissionGlue
from autopilot.params import AutopilotParams
from autopilot.types import Reference

PARAMS = AutopilotParams()
# Takeoff to 2 m (item 0), waypoints 1 and 2, NAV_LAND (3) where the path ends.
PLAN = MissionPlan(2.0, 0, ((3.0, 0.0, 2.0), (3.0, 3.0, 3.0)), (1, 2), 3, land_here=True)


def run():
    return mission_trajectory(PLAN, (0.0, 0.0, 0.0), PARAMS)


def test_acceptance_needs_the_time_and_the_radius():
    r = run()
    acc = Acceptance.of(r)
    assert [s for s, _, _ in acc.items] == [0, 1, 2]  # not the start, not NAV_LAND
    t0, t1, t2 = (t for _, t, _ in acc.items)
    takeoff = (0.0, 0.0, 2.0)
    assert acc.update(t0 - 0.01, takeoff, 0.3) == []  # there, but the path is not yet
    assert acc.update(t0, (0.0, 0.0, 1.6), 0.3) == []  # 0.4 m short of it
    got = acc.update(t0 + 0.1, (0.0, 0.0, 1.8), 0.3)
    assert [(p.seq, p.closest_m) for p in got] == [(0, None)]
    # Item 1 never within 0.3 m: passed (with how close) once the path is at item 2.
    assert acc.update(t1 + 0.5, (3.0, 0.5, 2.0), 0.3) == []
    got = acc.update(t2, (3.0, 1.0, 2.5), 0.3)
    assert [p.seq for p in got] == [1] and math.isclose(got[0].closest_m, 0.5)
    got = acc.update(t2 + 5.0, (3.0, 3.0, 3.1), 0.3)  # the last one: only the radius
    assert [(p.seq, p.closest_m) for p in got] == [(2, None)]
    assert acc.update(1e3, (3.0, 3.0, 3.0), 0.3) == []


def test_a_larger_nav_acc_rad_accepts_earlier():
    acc = Acceptance.of(run())
    t0 = acc.items[0][1]
    assert [p.seq for p in acc.update(t0, (0.0, 0.0, 1.6), 0.5)] == [0]


class FakeServer:
    def __init__(self) -> None:
        self.plan, self.count, self.active = PLAN, 4, False
        self.sent: list[tuple[str, int]] = []

    def set_current(self, seq, eps=()):
        self.sent.append(("current", seq))
        return True

    def item_reached(self, seq, eps):
        self.sent.append(("reached", seq))


def glue(params=PARAMS):
    srv = FakeServer()
    events: list = []
    g = MissionGlue(srv, lambda: params, lambda: Reference(), [], events)  # type: ignore[arg-type]
    return g, srv, events


def test_progress_and_landing_are_only_noted_in_the_tick_and_sent_after():
    g, srv, events = glue()
    traj, lands = g.factory()()
    assert lands and srv.active and srv.sent == [("current", 0)]
    t_end = traj.duration_s
    g.on_progress(t_end)  # the flight logic, inside the control tick
    g.on_landed()
    assert srv.sent == [("current", 0)]  # nothing sent before the inputs are
    g.after_tick((3.0, 3.0, 0.0), "AUTO.LOITER")  # landed at the last point, on the ground
    reached = [s for k, s in srv.sent if k == "reached"]
    assert reached == [0, 1, 2, 3]  # 0-1 passed (far below them now: said), 2 off too, 3 landed
    assert not srv.active and g.run is None
    assert sum("passed" in e.text for e in events) >= 2


def test_an_interrupted_mission_reaches_nothing_more():
    g, srv, _ = glue()
    g.factory()()
    g.on_progress(1.0)
    g.after_tick((0.0, 0.0, 0.5), "AUTO.RTL")
    assert g.run is None and not srv.active
    g.on_progress(100.0)
    g.after_tick((3.0, 3.0, 3.0), "AUTO.LOITER")
    assert [k for k, _ in srv.sent] == ["current"]


def test_nav_acc_rad_is_read_at_each_tick():
    wide = replace(PARAMS, mission=replace(PARAMS.mission, acceptance_radius_m=0.5))
    g, srv, _ = glue(wide)
    g.factory()()
    t0 = Acceptance.of(g.run).items[0][1]
    g.on_progress(t0)
    g.after_tick((0.0, 0.0, 1.6), "AUTO.MISSION")
    assert ("reached", 0) in srv.sent


def test_a_plan_of_only_do_items_has_no_position():
    """Only DO_CHANGE_SPEED: nothing to fly (autopilot.commands finishes it at once, as PX4)."""
    g, srv, _ = glue()
    assert g.factory().has_position
    srv.plan = MissionPlan(None, None, (), (), None, speed_mps=3.0)
    assert not g.factory().has_position
    srv.plan = MissionPlan(None, None, (), (), 0, land_here=True)  # NAV_LAND here: a position
    assert g.factory().has_position


class _Flight:
    def __init__(self, armed: bool, landed_state: int) -> None:
        self.armed, self.landed_state, self.modes = armed, landed_state, []

    def set_mode(self, name, **kw):
        self.modes.append(name)
        return True, ""


class _Ep:
    def __init__(self) -> None:
        self.texts: list[str] = []

    def statustext(self, severity, text) -> None:
        self.texts.append(text)


def test_starting_a_mission_with_nothing_to_fly_finishes_it():
    """autopilot.commands: on the ground "Mission finished, landed" and no mode change (no
    takeoff); in the air "Mission finished, loitering" and AUTO.LOITER (PX4's words)."""
    from types import SimpleNamespace

    from autopilot import commands
    from autopilot.flight.logic import LANDED_IN_AIR, LANDED_ON_GROUND
    from autopilot.mission_glue import MissionStart

    def start(flight, has_position=False):
        v = SimpleNamespace(flight=flight, mission_factory=lambda: MissionStart(
            lambda: (None, False), has_position))  # fmt: skip
        ep = _Ep()
        return commands.cmd_mission_start(v, ep, [0.0] * 7, -1), ep.texts, flight.modes

    assert start(_Flight(True, LANDED_ON_GROUND)) == ((0, ""), ["Mission finished, landed"], [])
    assert start(_Flight(True, LANDED_IN_AIR)) == (
        (0, ""), ["Mission finished, loitering"], ["AUTO.LOITER"])  # fmt: skip
    # disarmed, or a mission with a position: the ordinary start (the flight logic decides)
    assert start(_Flight(False, LANDED_ON_GROUND))[2] == ["AUTO.MISSION"]
    assert start(_Flight(True, LANDED_ON_GROUND), has_position=True)[2] == ["AUTO.MISSION"]
