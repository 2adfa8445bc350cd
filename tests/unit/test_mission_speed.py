"""MAV_CMD_DO_CHANGE_SPEED mission items (MAVSDK's mission plugin sends one after every
waypoint with a speed): accepted, checked, and the lowest horizontal speed asked for is the
mission's cruise speed, never above the flight limits."""

from __future__ import annotations

import math

import pytest

from autopilot.flight import mission as ms
from autopilot.params import AutopilotParams
from tests.unit.test_mission_plan import HOME, LIMITS, standard, wp


def speed(seq: int, v: float, kind: float = 1.0, frame: int = 2) -> ms.MissionItem:
    return ms.MissionItem(seq, frame, ms.MAV_CMD_DO_CHANGE_SPEED, kind, v, -1.0, 0.0, 0, 0, 0.0)


def with_speeds(*v: float) -> list[ms.MissionItem]:
    items = [ms.MissionItem(0, 6, ms.MAV_CMD_NAV_TAKEOFF, z=3.0)]
    for i, s in enumerate(v):
        items += [wp(len(items), 5.0 * (i + 1), 0.0, 3.0), speed(len(items) + 1, s)]
    return items


def test_speed_items_pass_the_checks_and_set_the_mission_speed() -> None:
    items = with_speeds(1.0, 0.5)
    for it in items:
        ms.check_item(it, HOME, HOME, LIMITS)
    plan = ms.plan_mission(items, HOME)
    assert plan.speed_mps == 0.5
    assert plan.point_seqs == (1, 3)  # speed items are no points
    p = AutopilotParams()
    slow = ms.mission_trajectory(plan, (0.0, 0.0, 0.0), p)
    fast = ms.mission_trajectory(ms.plan_mission(standard(), HOME), (0.0, 0.0, 0.0), p)
    peak = max(math.hypot(*slow.trajectory.sample(0.05 * k).velocity_mps[:2])
               for k in range(int(slow.trajectory.duration_s / 0.05)))  # fmt: skip
    assert peak <= 0.5 + 1e-6
    assert slow.trajectory.duration_s > fast.trajectory.duration_s


def test_a_speed_above_the_limits_does_not_raise_them() -> None:
    p = AutopilotParams()
    base, _ = ms.mission_speed_mps(p, [(0, 0, 3), (10, 0, 3)])
    assert ms.mission_speed_mps(p, [(0, 0, 3), (10, 0, 3)], 1000.0)[0] == base


@pytest.mark.parametrize(
    ("item", "why"),
    [
        (speed(1, -3.0), "speed -3"),
        (speed(1, math.inf), "speed inf"),
        (speed(1, 1.0, kind=7), "speed type 7"),
        (speed(1, 1.0, frame=9), "frame 9"),
    ],
)
def test_bad_speed_items_are_refused_with_the_reason(item, why) -> None:
    with pytest.raises(ms.MissionError, match=why):
        ms.check_item(item, HOME, HOME, LIMITS)


def test_no_change_and_climb_speeds_leave_the_cruise_speed() -> None:
    items = [*with_speeds(2.0)[:2], speed(2, -1.0), speed(3, 0.3, kind=2)]
    for it in items:
        ms.check_item(it, HOME, HOME, LIMITS)
    assert ms.plan_mission(items, HOME).speed_mps is None


def test_speed_items_are_reached_with_the_point_before_them() -> None:
    """MAVSDK's is_mission_finished waits for the last item, a DO_CHANGE_SPEED here."""
    items = with_speeds(1.0, 0.5)  # takeoff 0, wp 1, speed 2, wp 3, speed 4
    plan = ms.plan_mission(items, HOME)
    assert plan.followers == ((1, 2), (3, 4))
    run = ms.mission_trajectory(plan, (0.0, 0.0, 0.0), AutopilotParams())
    assert run.reached_between(-1.0, run.trajectory.duration_s + 1.0) == [0, 1, 2, 3, 4]
