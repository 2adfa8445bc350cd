"""Well-formed MAVLink with hostile values, against the real processes in lockstep: each is
refused with its answer (COMMAND_ACK, PARAM_VALUE with the old value, MISSION_ACK) and a
STATUSTEXT naming the problem, and the hovering vehicle does not move (the reference and the
estimate stay within 0.1 m, the mode and the arming state are unchanged).

One vehicle for the module, airborne at 1.5 m in AUTO.LOITER (`MIS_TAKEOFF_ALT` = 1.5 m, so
a NaN takeoff altitude, "the default", is where it already is). The table of answers is in
docs/mavlink.md ("Hostile values and the answers"); rejections on the ground are in
test_protocol_ground.py.
"""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass

import pytest
from pymavlink.dialects.v20 import common as mavlink

from quadsil import px4modes
from tests.support.protocol import (
    ACCEPTED,
    ARM_DISARM,
    ARMED_FLAG,
    CUSTOM_MODE_FLAG,
    DENIED,
    DO_REPOSITION,
    DO_SET_MODE,
    NAV_LAND,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    REQUEST_MESSAGE,
    SET_MESSAGE_INTERVAL,
    USER_1,
    Setpoints,
    Station,
    takeoff,
    vehicle,
)

pytestmark = pytest.mark.e2e

ALT_M = 1.5  # hover altitude above home
STILL_M = 0.1  # "did not move": reference and estimate within this of before
NAN, INF = math.nan, math.inf
LOITER = px4modes.lookup("AUTO.LOITER").custom_mode
OFFBOARD = px4modes.lookup("OFFBOARD").custom_mode
M_PER_DEG_LAT = 111_320.0  # close enough to place points 200 m away, far from any edge
REAL32, INT32 = 9, 6
# SET_POSITION_TARGET_LOCAL_NED type_mask groups (MAVLink POSITION_TARGET_TYPEMASK)
POS_IGN, VEL_IGN, ACC_IGN, YAW_IGN, RATE_IGN = 0b111, 0b111 << 3, 0b111 << 6, 1 << 10, 1 << 11


@dataclass(frozen=True)
class Home:
    lat: float  # deg
    lon: float  # deg
    alt: float  # m AMSL

    def north(self, m: float) -> float:
        """The latitude m metres north of home, deg."""
        return self.lat + m / M_PER_DEG_LAT


@dataclass
class Flying:
    st: Station
    home: Home


@pytest.fixture(scope="module")
def flying(tmp_path_factory) -> Flying:
    sections = {"flight": {"takeoff_alt_m": ALT_M}, "streams": {"heartbeat_hz": 10}}
    with vehicle(tmp_path_factory.mktemp("hostile"), sections) as v:
        hp = takeoff(v.st, ALT_M)
        yield Flying(v.st, Home(hp.latitude * 1e-7, hp.longitude * 1e-7, hp.altitude * 1e-3))
        assert v.ap.alive(), v.output()
        assert "Traceback" not in v.ap.output, v.ap.output[-3000:]


# --- "did not move" -------------------------------------------------------------------------


@dataclass(frozen=True)
class Pose:
    position: tuple[float, float, float]  # LOCAL_POSITION_NED, m
    target: tuple[float, float, float]  # POSITION_TARGET_LOCAL_NED: the controller's reference
    mode: int  # HEARTBEAT custom_mode


def _xyz(m) -> tuple[float, float, float]:
    return (m.x, m.y, m.z)


def pose(st: Station) -> Pose:
    c = st.cursor()
    lp = st.wait("LOCAL_POSITION_NED", cursor=c, timeout=3)
    pt = st.wait("POSITION_TARGET_LOCAL_NED", cursor=c, timeout=3)
    hb = st.wait("HEARTBEAT", cursor=c, timeout=3)
    assert hb.base_mode & ARMED_FLAG, "the vehicle must be armed and flying before a case"
    return Pose(_xyz(lp), _xyz(pt), hb.custom_mode)


def assert_unmoved(st: Station, before: Pose, cursor: int, settle_s: float = 0.25) -> None:
    """Everything since `cursor`: the reference never left `before`'s, the estimate is still
    there, the mode came back to (or stayed) `before`'s, still armed."""
    try:
        hb = st.wait("HEARTBEAT", lambda m: m.custom_mode == before.mode, 5.0, cursor)
    except TimeoutError:
        modes = {px4modes.decode(m.custom_mode) for m in st.since(cursor, "HEARTBEAT")}
        raise AssertionError(f"mode changed: {modes}, {st.texts(cursor)}") from None
    assert hb.base_mode & ARMED_FLAG, "disarmed"
    time.sleep(settle_s)
    st.wait("POSITION_TARGET_LOCAL_NED", timeout=2.0)  # and one more from now on
    st.wait("LOCAL_POSITION_NED", timeout=2.0)
    targets = st.since(cursor, "POSITION_TARGET_LOCAL_NED")
    worst = max(math.dist(_xyz(m), before.target) for m in targets)
    assert worst < STILL_M, (f"the reference moved {worst:.3f} m", before.target,
                             [_xyz(m) for m in targets][::4], st.texts(cursor))  # fmt: skip
    moved = math.dist(_xyz(st.since(cursor, "LOCAL_POSITION_NED")[-1]), before.position)
    assert moved < STILL_M, f"the vehicle moved {moved:.3f} m"
    last = st.since(cursor, "HEARTBEAT")[-1]
    assert last.custom_mode == before.mode, (px4modes.decode(last.custom_mode),
                                             st.texts(cursor))  # fmt: skip
    assert last.base_mode & ARMED_FLAG, st.texts(cursor)


def told(st: Station, fragment: str, cursor: int, timeout: float = 3.0) -> str:
    """The STATUSTEXT since `cursor` that says `fragment` (what was said instead, if none)."""
    try:
        return st.wait_text(fragment, cursor, timeout)
    except TimeoutError:
        raise AssertionError(f"no STATUSTEXT with {fragment!r}: {st.texts(cursor)}") from None


def check_ack(st: Station, ack, cmd: int, result: int) -> None:
    assert ack.command == cmd and ack.result == result, ack
    assert (ack.target_system, ack.target_component) == (st.sysid, st.compid), ack


# --- commands -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Cmd:
    """One command: COMMAND_LONG params (p1..p7), or COMMAND_INT when `frame` is set (then p5,
    p6 are x, y as sent: degE7 integers), the answer and a STATUSTEXT fragment."""

    cmd: int
    params: Callable[[Home], tuple[float, ...]]
    result: int
    text: str
    frame: int | None = None


def _here(h: Home, alt: float | None = None, yaw: float = NAN) -> tuple[float, ...]:
    return (-1, 0, 0, yaw, h.lat, h.lon, h.alt + ALT_M if alt is None else alt)


COMMANDS = {
    # NAV_TAKEOFF p7 altitude AMSL: NaN is "the default" (MAVLink, PX4), raised to it
    "takeoff-nan-default": Cmd(NAV_TAKEOFF, lambda h: (0, 0, 0, NAN, NAN, NAN, NAN),
                               ACCEPTED, "Takeoff to"),
    "takeoff-inf": Cmd(NAV_TAKEOFF, lambda h: (0, 0, 0, NAN, NAN, NAN, INF), DENIED, "inf"),
    "takeoff-minus-inf": Cmd(NAV_TAKEOFF, lambda h: (0, 0, 0, NAN, NAN, NAN, -INF), DENIED,
                             "-inf"),
    "takeoff-1e6-m": Cmd(NAV_TAKEOFF, lambda h: (0, 0, 0, NAN, NAN, NAN, 1e6), DENIED,
                         "absurd"),
    "takeoff-below-ground": Cmd(NAV_TAKEOFF, lambda h: (0, 0, 0, NAN, NAN, NAN, h.alt - 50),
                                ACCEPTED, "minimum takeoff altitude"),
    # DO_REPOSITION (COMMAND_LONG: degrees)
    "reposition-nan-lat": Cmd(DO_REPOSITION, lambda h: (-1, 0, 0, NAN, NAN, h.lon, h.alt + 2),
                              DENIED, "invalid position"),
    "reposition-inf-lon": Cmd(DO_REPOSITION, lambda h: (-1, 0, 0, NAN, h.lat, INF, h.alt + 2),
                              DENIED, "invalid position"),
    "reposition-nan-alt": Cmd(DO_REPOSITION, lambda h: _here(h, NAN), DENIED,
                              "invalid position"),
    "reposition-lat-91": Cmd(DO_REPOSITION, lambda h: (-1, 0, 0, NAN, 91.0, h.lon, h.alt + 2),
                             DENIED, "invalid position"),
    "reposition-200m-out": Cmd(DO_REPOSITION,
                               lambda h: (-1, 0, 0, NAN, h.north(200), h.lon, h.alt + 2),
                               DENIED, "geofence"),
    "reposition-above-ceiling": Cmd(DO_REPOSITION, lambda h: _here(h, h.alt + 80), DENIED,
                                    "geofence"),
    "reposition-underground": Cmd(DO_REPOSITION, lambda h: _here(h, h.alt - 5), DENIED,
                                  "above home"),
    "reposition-inf-yaw": Cmd(DO_REPOSITION, lambda h: _here(h, yaw=INF), DENIED, "yaw inf"),
    # DO_REPOSITION as COMMAND_INT: x, y degE7 integers (no NaN possible), z float
    "reposition-int-nan-z": Cmd(DO_REPOSITION,
                                lambda h: (-1, 0, 0, NAN, round(h.lat * 1e7),
                                           round(h.lon * 1e7), NAN),
                                DENIED, "invalid position", frame=6),
    "reposition-int-lat-100": Cmd(DO_REPOSITION,
                                  lambda h: (-1, 0, 0, NAN, 1_000_000_000,
                                             round(h.lon * 1e7), 2.0),
                                  DENIED, "invalid position", frame=6),
    "reposition-int-local-frame": Cmd(DO_REPOSITION, lambda h: (-1, 0, 0, NAN, 0, 0, -2.0),
                                      DENIED, "not global", frame=1),
    # DO_SET_MODE in the air
    "mode-nan-main": Cmd(DO_SET_MODE, lambda h: (CUSTOM_MODE_FLAG, NAN, 0), DENIED,
                         "unknown mode"),
    "mode-inf-sub": Cmd(DO_SET_MODE, lambda h: (CUSTOM_MODE_FLAG, 4, INF), DENIED,
                        "unknown mode"),
    "mode-nan-base": Cmd(DO_SET_MODE, lambda h: (NAN, 4, 3), DENIED, "custom"),
    "mode-manual-in-air": Cmd(DO_SET_MODE, lambda h: (CUSTOM_MODE_FLAG, 1, 0), DENIED,
                              "manual"),
    # USER_1: the onboard trajectory library (p1 id, p2 size, p3 rate, p4 duration, p5-7 origin)
    "traj-nan-id": Cmd(USER_1, lambda h: (NAN, NAN, NAN, NAN, NAN, NAN, NAN), DENIED,
                       "unknown trajectory"),
    "traj-id-2.5": Cmd(USER_1, lambda h: (2.5, NAN, NAN, NAN, NAN, NAN, NAN), DENIED,
                       "unknown trajectory"),
    "traj-negative-size": Cmd(USER_1, lambda h: (1, -1, NAN, NAN, NAN, NAN, NAN), DENIED,
                              "radius_m must be a positive"),
    "traj-inf-duration": Cmd(USER_1, lambda h: (1, 1, 0.5, INF, NAN, NAN, NAN), DENIED,
                             "duration_s must be a positive"),
    "traj-1e6-s": Cmd(USER_1, lambda h: (1, 1, 0.5, 1e6, NAN, NAN, NAN), DENIED, "one hour"),
    "traj-1e4-rad-s": Cmd(USER_1, lambda h: (1, 1, 1e4, 10, NAN, NAN, NAN), DENIED, "m/s"),
    "traj-radius-500m": Cmd(USER_1, lambda h: (1, 500, 0.005, 600, NAN, NAN, NAN), DENIED,
                            "geofence"),
    "traj-origin-1km": Cmd(USER_1, lambda h: (4, NAN, NAN, 5, 1000, 0, ALT_M), DENIED,
                           "geofence"),
    "traj-origin-inf": Cmd(USER_1, lambda h: (4, NAN, NAN, 5, 0, 0, INF), DENIED, "origin"),
    # SET_MESSAGE_INTERVAL (p1 message id, p2 interval us), REQUEST_MESSAGE
    "interval-nan": Cmd(SET_MESSAGE_INTERVAL, lambda h: (32, NAN), DENIED, "non-finite"),
    "interval-inf": Cmd(SET_MESSAGE_INTERVAL, lambda h: (32, INF), DENIED, "non-finite"),
    "interval-minus-5": Cmd(SET_MESSAGE_INTERVAL, lambda h: (32, -5), DENIED, "-1 off"),
    "interval-1us": Cmd(SET_MESSAGE_INTERVAL, lambda h: (32, 1), DENIED, "faster than"),
    "interval-nan-id": Cmd(SET_MESSAGE_INTERVAL, lambda h: (NAN, 100_000), DENIED,
                           "non-finite"),
    "request-nan-id": Cmd(REQUEST_MESSAGE, lambda h: (NAN,), DENIED, "message id"),
    "request-id-1e9": Cmd(REQUEST_MESSAGE, lambda h: (1e9,), DENIED, "not available"),
}  # fmt: skip


@pytest.mark.parametrize("case", COMMANDS.values(), ids=COMMANDS.keys())
def test_hostile_command_refused_vehicle_still(flying: Flying, case: Cmd) -> None:
    st, home = flying.st, flying.home
    before = pose(st)
    c = st.cursor()
    p = case.params(home)
    if case.frame is None:
        ack = st.command(case.cmd, *p)
    else:
        p1, p2, p3, p4, x, y, z = p
        ack = st.command_int(case.cmd, p1, p2, p3, p4, int(x), int(y), z, frame=case.frame)
    check_ack(st, ack, case.cmd, case.result)
    text = told(st, case.text, c)
    assert len(text) <= 50
    if case.cmd == NAV_TAKEOFF and case.result == ACCEPTED:
        told(st, "Takeoff complete", c, timeout=10.0)  # the (zero-length) climb is over
    assert_unmoved(st, before, c)


@pytest.mark.parametrize(
    ("target_system", "target_component"), [(2, 1), (1, 100)], ids=["other-vehicle", "camera"]
)
def test_command_for_someone_else_ignored_no_ack(
    flying: Flying, target_system: int, target_component: int
) -> None:
    """A forced disarm (p2 = 21196) for another vehicle, or for another component of ours,
    must not drop this one out of the sky, and gets no COMMAND_ACK (it is not ours to answer)."""
    st = flying.st
    before = pose(st)
    c = st.cursor()
    st.mav.command_long_send(target_system, target_component, ARM_DISARM, 0, 0, 21196,
                             0, 0, 0, 0, 0)  # fmt: skip
    st.mav.command_long_send(target_system, target_component, NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0)
    time.sleep(1.0)
    assert not st.since(c, "COMMAND_ACK"), st.since(c, "COMMAND_ACK")
    assert_unmoved(st, before, c, settle_s=0.0)


# --- parameters -----------------------------------------------------------------------------


@dataclass(frozen=True)
class ParamSet:
    name: str
    value: float
    text: str
    ptype: int = REAL32


PARAMS = {
    "gain-inf": ParamSet("FT_K1_X", INF, "FT_K1_X: must be finite"),
    "gain-minus-inf": ParamSet("FT_K2_Z", -INF, "FT_K2_Z: must be finite"),
    "smc-gain-negative": ParamSet("SMC_POS_LAM_X", -1.0, "SMC_POS_LAM_X"),
    "gain-absurd-1e30": ParamSet("FT_M2_R", 1e30, "FT_M2_R"),  # finite, far beyond 1e6
    "speed-nan": ParamSet("MPC_XY_VEL_MAX", NAN, "MPC_XY_VEL_MAX: must be finite"),
    "stream-rate-1000hz": ParamSet("QS_SR_ATT_HZ", 1000.0, "QS_SR_ATT_HZ"),
    "loop-rate-1e6": ParamSet("QS_LOOP_RATE", 1e6, "QS_LOOP_RATE"),
    "fence-negative": ParamSet("GF_MAX_HOR_DIST", -5.0, "GF_MAX_HOR_DIST"),
    "int-not-integer": ParamSet("NAV_DLL_ACT", 1.5, "must be an integer"),
    "enum-not-implemented": ParamSet("GF_ACTION", 4.0, "GF_ACTION"),
    "estimator-in-flight": ParamSet("QS_EST", 1.0, "cannot change in flight"),
    # a float sent as an integer type: bytewise or a cast? 2.0 read bytewise is 1073741824
    "float-as-int32": ParamSet("FT_K1_X", 2.0, "FT_K1_X: REAL32, sent as integer", INT32),
}


@pytest.mark.parametrize("case", PARAMS.values(), ids=PARAMS.keys())
def test_hostile_param_set_echoes_old_value(flying: Flying, case: ParamSet) -> None:
    st = flying.st
    old = st.param_read(case.name)
    before = pose(st)
    c = st.cursor()
    st.mav.param_set_send(st.target, 1, case.name.encode(), case.value, case.ptype)
    pv = st.wait("PARAM_VALUE", lambda m: m.param_id == case.name, 5.0, c)
    # the old value, bit for bit (INT32 is carried bytewise: compare the wire bytes)
    assert (pv.param_value, pv.param_type) == (old.param_value, old.param_type), (pv, old)
    assert (pv.param_index, pv.param_count) == (old.param_index, old.param_count)
    told(st, case.text, c)
    assert st.param_read(case.name).param_value == old.param_value
    assert_unmoved(st, before, c, settle_s=0.0)


def test_unknown_parameter_gets_no_phantom_value(flying: Flying) -> None:
    st = flying.st
    c = st.cursor()
    st.mav.param_set_send(st.target, 1, b"NO_SUCH_PARAM", 1.0, REAL32)
    told(st, "unknown 'NO_SUCH_PARAM'", c)
    time.sleep(0.5)
    assert not st.since(c, "PARAM_VALUE"), "a PARAM_VALUE would add a phantom parameter"


# --- missions -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Item:
    """A mission item: frame, command, param1, x, y (degrees or m), z; float: MISSION_ITEM."""

    frame: int
    command: int
    x: float
    y: float
    z: float
    param1: float = 0.0
    as_float: bool = False


def upload(st: Station, items: list[Item], count: int | None = None, timeout: float = 8.0):
    """Serve a mission upload as a ground station does; the MISSION_ACK that ends it."""
    c = st.cursor()
    st.mav.mission_count_send(st.target, 1, len(items) if count is None else count, 0)
    kinds = ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
    seen, end = c, time.monotonic() + timeout
    while time.monotonic() < end:
        got = st.since(seen)
        seen += len(got)
        for m in got:
            if m.get_type() not in kinds:
                continue
            if m.get_type() == "MISSION_ACK":
                return m
            it = items[m.seq]
            head = (st.target, 1, m.seq, it.frame, it.command, 0, 1, it.param1, 0, 0, NAN)
            if it.as_float:
                st.mav.mission_item_send(*head, it.x, it.y, it.z, 0)
            else:
                st.mav.mission_item_int_send(*head, round(it.x * 1e7), round(it.y * 1e7),
                                             it.z, 0)  # fmt: skip
        time.sleep(0.02)
    raise TimeoutError("no MISSION_ACK")


def stored_count(st: Station) -> int:
    c = st.cursor()
    st.mav.mission_request_list_send(st.target, 1, 0)
    n = st.wait("MISSION_COUNT", cursor=c, timeout=3.0).count
    st.mav.mission_ack_send(st.target, 1, 0, 0)  # not downloading the items: done
    return n


REL = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def _good(h: Home) -> list[Item]:
    return [Item(REL, NAV_TAKEOFF, 0, 0, 2.0), Item(REL, NAV_WAYPOINT, h.north(5), h.lon, 3.0),
            Item(REL, NAV_LAND, 0, 0, 0)]  # fmt: skip


def _with(h: Home, bad: Item) -> list[Item]:
    good = _good(h)
    return [good[0], bad, good[2]]


MISSIONS = {
    "waypoint-200m-out": (lambda h: _with(h, Item(REL, NAV_WAYPOINT, h.north(200), h.lon, 3)),
                          None, mavlink.MAV_MISSION_INVALID, "m from home"),
    "float-nan-lat": (lambda h: _with(h, Item(3, NAV_WAYPOINT, NAN, h.lon, 3, as_float=True)),
                      None, mavlink.MAV_MISSION_INVALID_PARAM5_X, "latitude nan"),
    "float-inf-lon": (lambda h: _with(h, Item(3, NAV_WAYPOINT, h.lat, INF, 3, as_float=True)),
                      None, mavlink.MAV_MISSION_INVALID_PARAM6_Y, "longitude inf"),
    "nan-alt": (lambda h: _with(h, Item(REL, NAV_WAYPOINT, h.north(5), h.lon, NAN)),
                None, mavlink.MAV_MISSION_INVALID_PARAM7, "altitude nan"),
    "above-ceiling": (lambda h: _with(h, Item(REL, NAV_WAYPOINT, h.north(5), h.lon, 60.0)),
                      None, mavlink.MAV_MISSION_INVALID_PARAM7, "> 50 m"),
    "inf-hold-time": (lambda h: _with(h, Item(REL, NAV_WAYPOINT, h.north(5), h.lon, 3, INF)),
                      None, mavlink.MAV_MISSION_INVALID_PARAM1, "param1 inf"),
    "unknown-command": (lambda h: _with(h, Item(REL, 31000, h.north(5), h.lon, 3)),
                        None, mavlink.MAV_MISSION_UNSUPPORTED, "command 31000"),
    "unsupported-frame": (lambda h: _with(h, Item(2, NAV_WAYPOINT, h.north(5), h.lon, 3)),
                          None, mavlink.MAV_MISSION_UNSUPPORTED_FRAME, "frame 2"),
    "count-65535": (_good, 65535, mavlink.MAV_MISSION_NO_SPACE, "65535 items"),
}  # fmt: skip


@pytest.fixture(scope="module")
def stored_mission(flying: Flying) -> int:
    ack = upload(flying.st, _good(flying.home))
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED, ack
    return len(_good(flying.home))


@pytest.mark.parametrize("case", MISSIONS.values(), ids=MISSIONS.keys())
def test_hostile_mission_refused_previous_kept(flying: Flying, stored_mission: int, case):
    items, count, result, text = case
    st = flying.st
    before = pose(st)
    c = st.cursor()
    ack = upload(st, items(flying.home), count)
    assert ack.type == result, ack
    assert (ack.target_system, ack.target_component, ack.mission_type) == (st.sysid, st.compid, 0)
    told(st, text, c)
    assert stored_count(st) == stored_mission, "a refused upload must keep the old mission"
    assert_unmoved(st, before, c, settle_s=0.0)


def test_empty_upload_clears_as_px4(flying: Flying, stored_mission: int) -> None:
    """Count 0 is not hostile: it is how a ground station clears (PX4 accepts it)."""
    st = flying.st
    before = pose(st)
    c = st.cursor()
    assert upload(st, [], 0).type == mavlink.MAV_MISSION_ACCEPTED
    assert stored_count(st) == 0
    assert_unmoved(st, before, c, settle_s=0.0)
    assert upload(st, _good(flying.home)).type == mavlink.MAV_MISSION_ACCEPTED  # for others


# --- offboard setpoints ---------------------------------------------------------------------


@dataclass(frozen=True)
class Sp:
    """A SET_POSITION_TARGET_LOCAL_NED: type_mask, position, velocity, accel, yaw, yaw rate
    (NED, relative to the hover point for positions)."""

    mask: int
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vel: tuple[float, float, float] = (0.0, 0.0, 0.0)
    acc: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw: float = 0.0
    yaw_rate: float = 0.0


ONLY_POS = VEL_IGN | ACC_IGN | YAW_IGN | RATE_IGN
SETPOINTS = {
    "nan-position": (Sp(ONLY_POS, pos=(NAN, 0, 0)), "non-finite position"),
    "inf-velocity": (Sp(POS_IGN | ACC_IGN | YAW_IGN | RATE_IGN, vel=(0, INF, 0)),
                     "non-finite velocity"),
    "nan-accel": (Sp(POS_IGN | VEL_IGN | YAW_IGN | RATE_IGN, acc=(0, 0, NAN)),
                  "non-finite acceleration"),
    "inf-yaw": (Sp(VEL_IGN | ACC_IGN | RATE_IGN, yaw=INF), "non-finite yaw"),
    "nan-yaw-rate": (Sp(VEL_IGN | ACC_IGN | YAW_IGN, yaw_rate=NAN), "non-finite yaw rate"),
    "20km-away": (Sp(ONLY_POS, pos=(20_000, 0, 0)), "position beyond"),
}  # fmt: skip


def send_setpoint(st: Station, at: tuple[float, float, float], sp: Sp) -> None:
    x, y, z = (a + b for a, b in zip(at, sp.pos, strict=True))
    st.mav.set_position_target_local_ned_send(0, st.target, 1, 1, sp.mask, x, y, z, *sp.vel,
                                              *sp.acc, sp.yaw, sp.yaw_rate)  # fmt: skip


def send_global_setpoint(st: Station, home: Home) -> None:
    """SET_POSITION_TARGET_GLOBAL_INT (not supported here) with a NaN altitude."""
    st.mav.set_position_target_global_int_send(
        0, st.target, 1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, ONLY_POS,
        round(home.lat * 1e7), round(home.lon * 1e7), NAN, 0, 0, 0, 0, 0, 0, 0, 0,
    )  # fmt: skip


def _burst(send: Callable[[], None], n: int = 5, hz: float = 20.0) -> None:
    for _ in range(n):
        send()
        time.sleep(1.0 / hz)


@pytest.fixture
def offboard(flying: Flying):
    """OFFBOARD, holding the hover point with a good 10 Hz position stream; LOITER after."""
    st = flying.st
    ref = _xyz(st.latest("POSITION_TARGET_LOCAL_NED"))
    good = Setpoints(st, hz=10.0)
    good.target = ref
    try:
        time.sleep(0.4)
        assert st.set_mode(px4modes.MAIN_OFFBOARD).result == ACCEPTED
        st.wait("HEARTBEAT", lambda m: m.custom_mode == OFFBOARD, 3.0)
        yield ref
    finally:
        assert st.set_mode(4, 3).result == ACCEPTED  # AUTO.LOITER
        good.stop()


SETPOINT_CASES = {**SETPOINTS, "global-int-nan-alt": (None, "GLOBAL_INT unsupported")}


@pytest.mark.parametrize("case", SETPOINT_CASES.values(), ids=SETPOINT_CASES.keys())
def test_hostile_setpoint_in_offboard_never_the_target(flying: Flying, offboard, case) -> None:
    sp, text = case
    st = flying.st
    before = pose(st)
    assert before.mode == OFFBOARD
    c = st.cursor()
    if sp is None:
        _burst(lambda: send_global_setpoint(st, flying.home))
    else:
        _burst(lambda: send_setpoint(st, offboard, sp))
    told(st, f"Offboard setpoint refused: {text}", c)
    assert_unmoved(st, before, c)


def test_hostile_stream_does_not_enter_offboard(flying: Flying) -> None:
    """Streaming only refused setpoints is no stream: OFFBOARD is denied, nothing flies."""
    st = flying.st
    before = pose(st)
    assert before.mode == LOITER
    c = st.cursor()
    nan_pos = Sp(ONLY_POS, pos=(NAN, NAN, NAN))
    _burst(lambda: send_setpoint(st, before.target, nan_pos), n=8)
    ack = st.set_mode(px4modes.MAIN_OFFBOARD)
    check_ack(st, ack, DO_SET_MODE, DENIED)
    told(st, "no setpoint stream", c)
    assert any("non-finite position" in t for t in st.texts(c)), st.texts(c)
    assert_unmoved(st, before, c)


# --- the parser: a partial frame from one client ---------------------------------------------


@pytest.mark.parametrize(
    "partial",
    [lambda f: f[:15], lambda f: f[:3], lambda f: b"\xfd\xff" + f[2:12]],
    ids=["truncated", "header-start", "length-255"],
)
def test_a_partial_frame_does_not_swallow_the_next_command(flying: Flying, partial) -> None:
    """A frame never spans UDP datagrams: what a stranger's datagram leaves unfinished must
    not eat the next client's command (the fuzz test's lost ACK). One try, no retry."""
    st = flying.st
    bind = next(iter(st.conn.clients))  # the autopilot's GCS port (it streams to us from it)
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        mav = mavlink.MAVLink(None, srcSystem=200, srcComponent=42)
        frame = mav.command_long_encode(1, 1, REQUEST_MESSAGE, 0, 242, 0, 0, 0, 0, 0, 0).pack(mav)
        stranger.sendto(partial(bytes(frame)), bind)
        time.sleep(0.1)
        ack = st.command(REQUEST_MESSAGE, 242, timeout=2.0)  # HOME_POSITION
        check_ack(st, ack, REQUEST_MESSAGE, ACCEPTED)
    finally:
        stranger.close()
