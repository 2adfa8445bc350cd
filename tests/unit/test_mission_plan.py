"""Mission items: checks (each refusal's MAV_MISSION_RESULT), plan in ENU, trajectory limits."""

from __future__ import annotations

import math

import pytest

from autopilot.flight import mission as ms
from autopilot.params import AutopilotParams
from quadsil.frames import GeoOrigin

HOME = GeoOrigin()
LIMITS = ms.MissionLimits()


def geo(north_m: float, east_m: float) -> tuple[int, int]:
    lat, lon, _ = HOME.ned_to_geodetic(north_m, east_m, 0.0)
    return round(lat * 1e7), round(lon * 1e7)


def wp(seq: int, n: float, e: float, alt: float, cmd: int = ms.MAV_CMD_NAV_WAYPOINT, frame=6):
    x, y = geo(n, e)
    return ms.MissionItem(seq, frame, cmd, 0.0, 0.0, 0.0, math.nan, x, y, alt)


def standard() -> list[ms.MissionItem]:
    return [
        ms.MissionItem(0, 6, ms.MAV_CMD_NAV_TAKEOFF, z=3.0),
        wp(1, 5.0, 0.0, 3.0),
        wp(2, 5.0, 5.0, 4.0),
        wp(3, 0.0, 5.0, 4.0),
        ms.MissionItem(4, 6, ms.MAV_CMD_NAV_LAND),
    ]


def test_standard_mission_items_pass_and_plan_in_enu():
    items = standard()
    for it in items:
        ms.check_item(it, HOME, HOME, LIMITS)
    plan = ms.plan_mission(items, HOME)
    assert plan.takeoff_alt_m == pytest.approx(3.0, abs=1e-6) and plan.takeoff_seq == 0
    assert plan.point_seqs == (1, 2, 3) and plan.land_seq == 4 and plan.land_here
    # north 5 m -> ENU y = 5; east 5 m -> ENU x = 5 (projection round trip: sub-cm)
    assert plan.points_enu[0] == pytest.approx((0.0, 5.0, 3.0), abs=0.01)
    assert plan.points_enu[1] == pytest.approx((5.0, 5.0, 4.0), abs=0.01)


def test_frames_agree_amsl_relative_local():
    x, y = geo(10.0, -4.0)
    rel = ms.MissionItem(0, ms.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 16, x=x, y=y, z=3.0)
    amsl = ms.MissionItem(0, ms.MAV_FRAME_GLOBAL_INT, 16, x=x, y=y, z=HOME.alt_m + 3.0)
    local = ms.MissionItem(0, ms.MAV_FRAME_LOCAL_NED, 16, x=100000, y=-40000, z=-3.0)
    for it in (rel, amsl, local):
        assert ms.item_position_enu(it, HOME, HOME) == pytest.approx((-4.0, 10.0, 3.0), abs=0.01)


def test_origin_differs_from_home():
    origin = GeoOrigin(HOME.lat_deg, HOME.lon_deg, HOME.alt_m - 10.0)  # local frame 10 m lower
    it = wp(0, 0.0, 0.0, 3.0)
    assert ms.item_position_enu(it, HOME, origin)[2] == pytest.approx(13.0, abs=1e-6)


@pytest.mark.parametrize(
    ("item", "result"),
    [
        (ms.MissionItem(0, 6, 177), ms.MAV_MISSION_UNSUPPORTED),  # DO_JUMP
        (ms.MissionItem(0, 11, 16, z=3.0), ms.MAV_MISSION_UNSUPPORTED_FRAME),  # terrain
        (ms.MissionItem(0, 6, 16, x=91 * 10**7, z=3.0), ms.MAV_MISSION_INVALID_PARAM5_X),
        (ms.MissionItem(0, 6, 16, x=geo(0, 0)[0], y=181 * 10**7, z=3.0),
         ms.MAV_MISSION_INVALID_PARAM6_Y),
        (ms.MissionItem(0, 6, 16, x=geo(0, 0)[0], y=geo(0, 0)[1], z=math.nan),
         ms.MAV_MISSION_INVALID_PARAM7),
        (ms.MissionItem(0, 6, 16, param1=-1.0, z=3.0), ms.MAV_MISSION_INVALID_PARAM1),
        (ms.MissionItem(0, 6, 16, param4=math.inf, z=3.0), ms.MAV_MISSION_INVALID_PARAM4),
        (wp(0, 0.0, 0.0, 0.1), ms.MAV_MISSION_INVALID_PARAM7),  # below QS_MIS_ALT_MIN
        (wp(0, 0.0, 0.0, 60.0), ms.MAV_MISSION_INVALID_PARAM7),  # above GF_MAX_VER_DIST
        (wp(0, 80.0, 80.0, 3.0), ms.MAV_MISSION_INVALID),  # 113 m > GF_MAX_HOR_DIST
    ],
)  # fmt: skip
def test_check_item_refusals(item, result):
    with pytest.raises(ms.MissionError) as e:
        ms.check_item(item, HOME, HOME, LIMITS)
    assert e.value.result == result and e.value.reason.startswith("item 0")


def test_nan_latitude_of_a_float_item_is_param5():
    with pytest.raises(ms.MissionError) as e:
        ms.item_from_float(2, 6, 16, (0, 0, 0, math.nan), math.nan, 8.5, 3.0)
    assert e.value.result == ms.MAV_MISSION_INVALID_PARAM5_X


def test_no_home_refused():
    with pytest.raises(ms.MissionError) as e:
        ms.check_item(wp(0, 0, 0, 3.0), None, None, LIMITS)
    assert e.value.result == ms.MAV_MISSION_ERROR


def test_geofence_off_uses_sane_bound():
    p = AutopilotParams()
    off = ms.MissionLimits.from_params(
        type(p)(geofence=type(p.geofence)(max_hor_dist_m=0.0, max_ver_dist_m=0.0))
    )
    ms.check_item(wp(0, 80.0, 80.0, 60.0), HOME, HOME, off)
    assert off.max_hor_dist_m == ms.SANE_DIST_M


@pytest.mark.parametrize(
    ("items", "result"),
    [
        ([wp(0, 1, 1, 3), ms.MissionItem(1, 6, ms.MAV_CMD_NAV_TAKEOFF, z=3.0)],
         ms.MAV_MISSION_INVALID_SEQUENCE),
        ([ms.MissionItem(0, 6, ms.MAV_CMD_NAV_LAND), wp(1, 1, 1, 3)],
         ms.MAV_MISSION_INVALID_SEQUENCE),
        ([wp(1, 1, 1, 3)], ms.MAV_MISSION_INVALID_SEQUENCE),
    ],
)  # fmt: skip
def test_plan_refuses_bad_order(items, result):
    with pytest.raises(ms.MissionError) as e:
        ms.plan_mission(items, HOME)
    assert e.value.result == result


def _sampled(traj, dt=0.01):
    n = int(traj.duration_s / dt) + 2
    return [traj.sample(i * dt) for i in range(n)]


def test_trajectory_passes_every_waypoint_within_the_flight_limits():
    p = AutopilotParams()
    plan = ms.plan_mission(standard(), HOME)
    mt = ms.mission_trajectory(plan, (0.0, 0.0, 0.0), p)
    traj = mt.trajectory
    assert mt.point_seqs == (-1, 0, 1, 2, 3) and mt.land_seq == 4
    # at each point's time the reference is at that point
    for t, pt in zip(mt.times_s, traj.points_m, strict=True):
        assert traj.sample(t).position_m == pytest.approx(pt, abs=1e-9)
    assert traj.points_m[1] == pytest.approx((0.0, 0.0, 3.0))  # vertical takeoff climb
    refs = _sampled(traj)
    f = p.flight
    vxy = max(math.hypot(r.velocity_mps[0], r.velocity_mps[1]) for r in refs)
    vup = max(r.velocity_mps[2] for r in refs)
    vdn = -min(r.velocity_mps[2] for r in refs)
    axy = max(math.hypot(r.accel_mps2[0], r.accel_mps2[1]) for r in refs)
    aup = max(r.accel_mps2[2] for r in refs)
    assert vxy <= min(p.mission.cruise_speed_mps, f.max_speed_xy_mps) + 1e-9
    assert vup <= f.max_speed_up_mps + 1e-9 and vdn <= f.max_speed_down_mps + 1e-9
    assert axy <= f.max_accel_xy_mps2 + 1e-9 and aup <= f.max_accel_up_mps2 + 1e-9
    # it starts and ends at rest: no jump when the flight logic switches to it
    assert refs[0].velocity_mps == pytest.approx((0, 0, 0))
    assert traj.sample(traj.duration_s).velocity_mps == pytest.approx((0, 0, 0))


def test_takeoff_skipped_when_higher_and_reached_between():
    plan = ms.plan_mission(standard(), HOME)
    mt = ms.mission_trajectory(plan, (0.0, 0.0, 6.0), AutopilotParams())
    assert mt.trajectory.points_m[1][2] == 6.0  # no descent to the takeoff altitude
    t = mt.times_s
    assert mt.reached_between(-1.0, 0.0) == []
    assert mt.reached_between(0.0, t[2]) == [0, 1]
    assert mt.reached_between(t[2], t[-1] + 1.0) == [2, 3]


def test_land_at_a_given_spot_flies_there_at_the_last_altitude():
    items = [*standard()[:4], wp(4, 2.0, 2.0, 0.0, cmd=ms.MAV_CMD_NAV_LAND)]
    plan = ms.plan_mission(items, HOME)
    assert not plan.land_here and plan.point_seqs[-1] == 4
    mt = ms.mission_trajectory(plan, (0.0, 0.0, 0.0), AutopilotParams())
    assert mt.trajectory.points_m[-1] == pytest.approx((2.0, 2.0, 4.0), abs=0.01)
