"""Field-by-field protocol tests in flight, against the real processes in lockstep: landed
states and modes through a flight, HOME_POSITION, GLOBAL_POSITION_INT vs LOCAL_POSITION_NED,
ATTITUDE vs ATTITUDE_QUATERNION, POSITION_TARGET_LOCAL_NED; offboard position setpoints to two
points and a stale stream (hold, then land); a MAV_CMD_USER_1 trajectory with progress; a
mission (NAV_TAKEOFF, waypoints, NAV_LAND) with MISSION_ITEM_REACHED.
"""

from __future__ import annotations

import itertools
import math
import time

import pytest

from quadsil import px4modes
from quadsil.frames import GeoOrigin
from tests.support.protocol import (
    ACCEPTED,
    ARMED_FLAG,
    IN_AIR,
    LANDING,
    NAV_LAND,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    ON_GROUND,
    REQUEST_MESSAGE,
    SET_MESSAGE_INTERVAL,
    TAKEOFF,
    USER_1,
    Setpoints,
    Station,
    angle_diff,
    quat_to_euler,
    takeoff,
    vehicle,
)

pytestmark = pytest.mark.e2e

# PX4 raises a takeoff below home + MIS_TAKEOFF_ALT (2.5 m) to it: 1 m lets 2 m stand.
LOW_TAKEOFF_ALT = {"flight": {"takeoff_alt_m": 1.0}}
MODE = {name: m.custom_mode for name, m in px4modes.MODES.items()}


def _pairs(st: Station, c: int, a: str, b: str) -> list[tuple]:
    """Messages of kinds a and b built from the same snapshot (equal time_boot_ms)."""
    bs = {m.time_boot_ms: m for m in st.since(c, b)}
    return [(m, bs[m.time_boot_ms]) for m in st.since(c, a) if m.time_boot_ms in bs]


def _wait_pairs(st: Station, c: int, a: str, b: str, n: int = 3) -> list[tuple]:
    """At least n pairs (a, b) from one snapshot: a condition, not a wall-clock window (the
    streams' due times share one grid, so each `a` has its `b` when b's rate divides a's)."""
    st.until(lambda: len(_pairs(st, c, a, b)) >= n, 30.0, f"{n} {a}/{b} pairs")
    return _pairs(st, c, a, b)


def _landed_states(st: Station, c: int) -> list[int]:
    seq: list[int] = []
    for m in st.since(c, "EXTENDED_SYS_STATE"):
        if not seq or seq[-1] != m.landed_state:
            seq.append(m.landed_state)
    return seq


def test_flight_fields_offboard_and_stale_stream(tmp_path) -> None:
    sections = {
        # COM_OF_LOSS_T 2 s of wall time (PX4: 1 s): at load 10 the test's own 10 Hz stream
        # can stall for a second (the offboard flight below failed so in session 5).
        "failsafe": {"offboard_loss_timeout_s": 2.0, "offboard_loss_land_s": 3.0},
        # AUTO.TAKEOFF lasts ~0.6 s of wall time in lockstep: 20 Hz heartbeats to see it.
        "streams": {"heartbeat_hz": 20.0},
        **LOW_TAKEOFF_ALT,
    }
    with vehicle(tmp_path, sections) as v:
        st = v.st
        # TAKEOFF lasts until 0.3 m up: well under a second of wall time in lockstep, so
        # sample the landed state at 50 Hz instead of the default 2 Hz.
        assert st.command(SET_MESSAGE_INTERVAL, 245, 20_000).result == ACCEPTED
        c0 = st.cursor()
        home = takeoff(st, 2.0)
        # Landed states and modes through the takeoff (PX4: TAKEOFF then IN_AIR; AUTO.TAKEOFF
        # until the climb is done, then AUTO.LOITER).
        assert _landed_states(st, c0)[-3:] == [ON_GROUND, TAKEOFF, IN_AIR]
        modes = [m.custom_mode for m in st.since(c0, "HEARTBEAT") if m.base_mode & ARMED_FLAG]
        assert MODE["AUTO.TAKEOFF"] in modes, [hex(x) for x in modes]
        hb = st.wait("HEARTBEAT", lambda m: m.custom_mode == MODE["AUTO.LOITER"], 20)
        assert hb.base_mode & ARMED_FLAG and hb.system_status == 4  # ACTIVE

        # HOME_POSITION: where it armed, geodetic and local agreeing with each other.
        gh = GeoOrigin(home.latitude * 1e-7, home.longitude * 1e-7, home.altitude * 1e-3)
        assert abs(home.z) < 0.5 and math.hypot(home.x, home.y) < 0.5

        _check_global_vs_local(st, gh, home)
        _check_attitude_vs_quaternion(st)
        _check_position_target(st, home, 2.0)

        _offboard_two_points_then_stale(st, home)


def _check_global_vs_local(st: Station, gh: GeoOrigin, home) -> None:
    c = st.cursor()
    # Only messages due in the same pass share a snapshot (a time_boot_ms).
    pairs = _wait_pairs(st, c, "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED")
    for g, loc in pairs:
        n, e, d = gh.geodetic_to_ned(g.lat * 1e-7, g.lon * 1e-7, g.alt * 1e-3)
        # degE7 quantisation is 1.1 cm north, 0.75 cm east; mm in altitude.
        assert abs(n - (loc.x - home.x)) < 0.02 and abs(e - (loc.y - home.y)) < 0.02
        assert abs(d - (loc.z - home.z)) < 0.002
        assert abs(g.relative_alt * 1e-3 - (home.z - loc.z)) < 0.002
        for gv, lv in ((g.vx, loc.vx), (g.vy, loc.vy), (g.vz, loc.vz)):
            assert abs(gv * 0.01 - lv) < 0.006  # cm/s rounding
    # heading vs ATTITUDE.yaw
    att = st.latest("ATTITUDE")
    g = st.latest("GLOBAL_POSITION_INT")
    assert abs(angle_diff(math.radians(g.hdg / 100), att.yaw)) < 0.05


def _check_attitude_vs_quaternion(st: Station) -> None:
    c = st.cursor()
    pairs = _wait_pairs(st, c, "ATTITUDE_QUATERNION", "ATTITUDE")
    for q, a in pairs:
        assert abs(math.hypot(q.q1, q.q2, q.q3, q.q4) - 1.0) < 1e-5
        r, p, y = quat_to_euler((q.q1, q.q2, q.q3, q.q4))
        assert abs(angle_diff(r, a.roll)) < 1e-4
        assert abs(angle_diff(p, a.pitch)) < 1e-4
        assert abs(angle_diff(y, a.yaw)) < 1e-4
        for x, z in ((q.rollspeed, a.rollspeed), (q.pitchspeed, a.pitchspeed),
                     (q.yawspeed, a.yawspeed)):  # fmt: skip
            assert abs(x - z) < 1e-6


def _check_position_target(st: Station, home, alt: float) -> None:
    c = st.cursor()
    pairs = _wait_pairs(st, c, "POSITION_TARGET_LOCAL_NED", "LOCAL_POSITION_NED", 1)
    for t, loc in pairs:
        assert t.coordinate_frame == 1  # MAV_FRAME_LOCAL_NED
        assert abs(t.z - (home.z - alt)) < 1e-3 and abs(t.vz) < 1e-3  # holding at alt
        # The controller tracks it (docs/controller.md: cm-level in a calm hover).
        assert math.dist((t.x, t.y, t.z), (loc.x, loc.y, loc.z)) < 0.1


def _offboard_two_points_then_stale(st: Station, home) -> None:
    here = st.latest("LOCAL_POSITION_NED")
    c0 = st.cursor()
    sp = Setpoints(st, hz=10.0)
    try:
        sp.target = (here.x, here.y, here.z)
        time.sleep(0.5)  # the stream is alive before the switch (PX4 wants it first)
        assert st.set_mode(px4modes.MAIN_OFFBOARD).result == ACCEPTED
        st.wait("HEARTBEAT", lambda m: m.custom_mode == MODE["OFFBOARD"], 3)
        for target in ((home.x + 2.0, home.y + 1.0, home.z - 2.5),
                       (home.x - 1.0, home.y - 1.5, home.z - 1.5)):  # fmt: skip
            sp.target = target

            def at(m, target=target):
                close = math.dist((m.x, m.y, m.z), target) < 0.15
                return close and math.hypot(m.vx, m.vy, m.vz) < 0.1

            try:
                st.wait("LOCAL_POSITION_NED", at, 40)
            except TimeoutError as e:  # say why: an offboard loss (a stalled stream) or not
                hb = st.latest("HEARTBEAT")
                texts = [m.text for m in st.since(c0, "STATUSTEXT")][-5:]
                raise AssertionError(f"{e}; mode {hb.custom_mode:#x}, position "
                                     f"{st.latest('LOCAL_POSITION_NED')}, texts {texts}") from e
            # The reference streamed back is the setpoint, reached.
            st.wait(
                "POSITION_TARGET_LOCAL_NED",
                lambda m, target=target: math.dist((m.x, m.y, m.z), target) < 1e-3,
                5,
            )
        c = st.cursor()
    finally:
        sp.stop()
    t_lost = time.monotonic()
    # COM_OF_LOSS_T = 2 s: hold position (AUTO.LOITER) with a warning...
    st.wait_text("offboard", c, 6)
    hb = st.wait("HEARTBEAT", lambda m: m.custom_mode == MODE["AUTO.LOITER"], 3, c)
    assert hb.base_mode & ARMED_FLAG
    held = st.latest("LOCAL_POSITION_NED")
    assert math.dist((held.x, held.y, held.z), sp.target) < 0.3
    # ... then land after QS_OBL_LAND_T = 3 s more (wall clock, both).
    st.wait("HEARTBEAT", lambda m: m.custom_mode == MODE["AUTO.LAND"], 10, c)
    assert time.monotonic() - t_lost > 2.0 + 3.0 - 0.5  # the last setpoint went out before t_lost
    st.wait_text("landing", c, 5)
    st.wait("HEARTBEAT", lambda m: not m.base_mode & ARMED_FLAG, 60, c)
    st.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == ON_GROUND, 3, c)
    assert _landed_states(st, c)[-2:] == [LANDING, ON_GROUND]


def test_user1_trajectory_flown_with_progress(tmp_path) -> None:
    with vehicle(tmp_path, LOW_TAKEOFF_ALT) as v:
        st = v.st
        takeoff(st, 2.0)
        assert st.command(SET_MESSAGE_INTERVAL, 85, 20_000).result == ACCEPTED  # 50 Hz
        assert st.command(SET_MESSAGE_INTERVAL, 251, 50_000).result == ACCEPTED  # 20 Hz
        time.sleep(0.5)
        c = st.cursor()
        before = st.latest("POSITION_TARGET_LOCAL_NED")
        # circle: radius 1 m, 1 rad/s, 8 s; origin NaN: starts where the reference is
        ack = st.command(USER_1, 1, 1.0, 1.0, 8.0, math.nan, math.nan, math.nan)
        assert ack.result == ACCEPTED
        st.wait("HEARTBEAT", lambda m: m.custom_mode == MODE["AUTO.TRAJECTORY"], 3, c)
        st.wait_text("trajectory circle complete", c, 40)
        st.wait("HEARTBEAT", lambda m: m.custom_mode == MODE["AUTO.LOITER"], 3, c)
        prog = [m.value for m in st.since(c, "NAMED_VALUE_FLOAT") if m.name == "traj_prog"]
        assert len(prog) >= 10, prog
        assert prog == sorted(prog) and prog[0] < 0.2 and prog[-1] > 0.9, prog
        targets = st.since(c, "POSITION_TARGET_LOCAL_NED")
        # No jump, at the start or later: between two references dt apart (simulated time)
        # the reference moves at most v dt, v = 3 m/s above any speed it is allowed.
        for a, b in itertools.pairwise([before, *targets]):
            dt = (b.time_boot_ms - a.time_boot_ms) / 1000.0
            step = math.dist((a.x, a.y, a.z), (b.x, b.y, b.z))
            assert step <= 3.0 * dt + 0.01, (step, dt)
        # The references span a circle of diameter 2 m; the vehicle follows them.
        xs, ys = [t.x for t in targets], [t.y for t in targets]
        span = max(math.hypot(a - b, c2 - d) for a, c2 in zip(xs, ys, strict=True)
                   for b, d in zip(xs[::5], ys[::5], strict=True))  # fmt: skip
        assert 1.8 < span < 2.3, span  # the 2 s blend into the circle bulges a little
        for t, loc in _pairs(st, c, "POSITION_TARGET_LOCAL_NED", "LOCAL_POSITION_NED"):
            assert math.dist((t.x, t.y, t.z), (loc.x, loc.y, loc.z)) < 0.25


KINDS = ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")


def _mission_upload(st: Station, items: list[tuple[int, float, float, float]]):
    c = st.cursor()
    st.mav.mission_count_send(st.target, 1, len(items), 0)
    served = c
    end = time.monotonic() + 10
    while time.monotonic() < end:
        new = st.since(served)
        served += len(new)
        got = [m for m in new if m.get_type() in KINDS]
        for m in got:
            if m.get_type() == "MISSION_ACK":
                return m
            cmd, lat, lon, alt = items[m.seq]
            st.mav.mission_item_int_send(
                st.target, 1, m.seq, 6, cmd, int(m.seq == 0), 1, 0, 0, 0, math.nan,
                round(lat * 1e7), round(lon * 1e7), alt, 0,
            )  # fmt: skip
        time.sleep(0.02)
    raise TimeoutError("no MISSION_ACK")


WPS_NEU = [(3.0, 0.0, 2.0), (3.0, 3.0, 3.0)]  # north, east, up from home, m


@pytest.fixture(scope="module")
def mission_flight(tmp_path_factory):
    """One mission flown (NAV_TAKEOFF, two waypoints, NAV_LAND here): (home, messages)."""
    with vehicle(tmp_path_factory.mktemp("mission")) as v:
        st = v.st
        st.arm_when_ready()
        st.command(REQUEST_MESSAGE, 242)
        home = st.latest("HOME_POSITION")
        gh = GeoOrigin(home.latitude * 1e-7, home.longitude * 1e-7, home.altitude * 1e-3)
        items = [(NAV_TAKEOFF, 0.0, 0.0, 2.0)]
        for n, e, u in WPS_NEU:
            lat, lon, _ = gh.ned_to_geodetic(n, e, -u)
            items.append((NAV_WAYPOINT, lat, lon, u))
        items.append((NAV_LAND, 0.0, 0.0, 0.0))  # lat = lon = 0: land where it is
        ack = _mission_upload(st, items)
        assert ack.type == 0, ack  # MAV_MISSION_ACCEPTED
        assert st.command(SET_MESSAGE_INTERVAL, 245, 20_000).result == ACCEPTED
        c = st.cursor()
        assert st.set_mode(4, 4).result == ACCEPTED  # AUTO.MISSION
        st.wait("HEARTBEAT", lambda m: m.custom_mode == MODE["AUTO.MISSION"], 3, c)
        st.wait("HEARTBEAT", lambda m: not m.base_mode & ARMED_FLAG, 120, c)
        time.sleep(0.5)
        assert v.ap.alive(), v.output()
        yield home, st.since(c)


def test_mission_takeoff_waypoints_land_with_item_reached(mission_flight) -> None:
    home, log = mission_flight
    reached = [m.seq for m in log if m.get_type() == "MISSION_ITEM_REACHED"]
    assert reached[:3] == [0, 1, 2], reached
    current = [m.seq for m in log if m.get_type() == "MISSION_CURRENT"]
    assert {1, 2, 3} <= set(current), current
    # Where each waypoint was reported reached, the vehicle was at it.
    last = None
    for m in log:
        if m.get_type() == "LOCAL_POSITION_NED":
            last = m
        elif m.get_type() == "MISSION_ITEM_REACHED" and m.seq in (1, 2) and last is not None:
            n, e, u = WPS_NEU[m.seq - 1]
            target = (home.x + n, home.y + e, home.z - u)
            assert math.dist((last.x, last.y, last.z), target) < 0.5, (m.seq, last)
    states = [m.landed_state for m in log if m.get_type() == "EXTENDED_SYS_STATE"]
    assert IN_AIR in states and states[-1] == ON_GROUND and LANDING in states
    end = [m for m in log if m.get_type() == "LOCAL_POSITION_NED"][-1]
    n, e, _ = WPS_NEU[-1]
    assert math.hypot(end.x - home.x - n, end.y - home.y - e) < 0.5, "landed elsewhere"


def test_mission_land_item_reported_reached(mission_flight) -> None:
    _, log = mission_flight
    reached = [m.seq for m in log if m.get_type() == "MISSION_ITEM_REACHED"]
    assert reached == [0, 1, 2, 3], reached
