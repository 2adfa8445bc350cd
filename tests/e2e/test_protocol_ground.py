"""Field-by-field protocol tests on the ground, against the real processes in lockstep:
identity, SYS_STATUS, AUTOPILOT_VERSION, message intervals, the command protocol (one ACK
per command, retransmissions, unknown commands) and every rejection path with its STATUSTEXT.

One vehicle for the module; each test leaves it disarmed on the ground in AUTO.LOITER.
"""

from __future__ import annotations

import itertools
import math
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from quadsil import px4modes
from tests.support.protocol import (
    ACCEPTED,
    ARM_DISARM,
    ARMED_FLAG,
    CUSTOM_MODE_FLAG,
    DENIED,
    DO_SET_MODE,
    MISSION_START,
    NAV_LAND,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    ON_GROUND,
    REQUEST_MESSAGE,
    SET_MESSAGE_INTERVAL,
    UNSUPPORTED,
    Station,
    vehicle,
)

pytestmark = pytest.mark.e2e

# MAV_SYS_STATUS_SENSOR bits, from the MAVLink spec (not from the autopilot's code)
GYRO, ACCEL, MAG, BARO, GPS = 1, 2, 4, 8, 32
AHRS, PREARM_CHECK = 0x200000, 0x10000000
# MAV_PROTOCOL_CAPABILITY bits
CAP_PARAM_FLOAT, CAP_MISSION_INT, CAP_COMMAND_INT = 2, 4, 8
CAP_SET_ATTITUDE_TARGET, CAP_SET_POSITION_TARGET_LOCAL_NED = 64, 128
CAP_SET_POSITION_TARGET_GLOBAL_INT, CAP_TERRAIN, CAP_FTP, CAP_MAVLINK2 = 256, 512, 1024, 8192
MSG_AUTOPILOT_VERSION, MSG_LOCAL_POSITION_NED, MSG_HEARTBEAT = 148, 32, 0
MAV_CMD_USER_2 = 31011
MAV_CMD_GET_MESSAGE_INTERVAL = 510
DO_CHANGE_SPEED = 178


@pytest.fixture(scope="module")
def st(tmp_path_factory) -> Station:
    with vehicle(tmp_path_factory.mktemp("ground")) as v:
        # Pre-arm checks pass once the estimator has converged: wait for it once, here.
        v.st.wait("SYS_STATUS", lambda m: m.onboard_control_sensors_health & PREARM_CHECK, 40)
        yield v.st
        assert v.ap.alive(), v.output()


def test_heartbeat_identity_and_rate(st: Station) -> None:
    c = st.cursor()
    time.sleep(3.2)
    hbs = [(t, m) for t, m in st.timed(c, "HEARTBEAT") if m.get_srcSystem() == st.target]
    assert len(hbs) >= 3
    for _, m in hbs:
        assert m.type == 2  # MAV_TYPE_QUADROTOR
        assert m.autopilot == 12  # MAV_AUTOPILOT_PX4
        assert m.base_mode & CUSTOM_MODE_FLAG
        assert not m.base_mode & ARMED_FLAG
        assert m.custom_mode == px4modes.lookup("AUTO.LOITER").custom_mode == 3 << 24 | 4 << 16
        assert m.system_status == 3  # MAV_STATE_STANDBY
        assert m.get_srcComponent() == 1  # MAV_COMP_ID_AUTOPILOT1
        assert m.mavlink_version == 3
    gaps = [b[0] - a[0] for a, b in itertools.pairwise(hbs)]
    assert all(0.7 < g < 1.3 for g in gaps), f"HEARTBEAT not at 1 Hz: gaps {gaps}"


def test_sys_status_sensor_bits_and_prearm(st: Station) -> None:
    m = st.latest("SYS_STATUS")
    need = GYRO | ACCEL | MAG | BARO | GPS | AHRS | PREARM_CHECK
    assert m.onboard_control_sensors_present & need == need
    assert m.onboard_control_sensors_enabled & need == need
    # Converged on the ground, disarmed: every sensor healthy and the pre-arm check passing.
    assert m.onboard_control_sensors_health & need == need, hex(m.onboard_control_sensors_health)
    # No battery is simulated: a constant healthy one (docs/mavlink.md).
    assert m.voltage_battery == 16800 and m.battery_remaining == 100
    ext = st.latest("EXTENDED_SYS_STATE")
    assert ext.landed_state == ON_GROUND


def test_gps_raw_int_fields(st: Station) -> None:
    g = st.latest("GPS_RAW_INT")
    gp = st.latest("GLOBAL_POSITION_INT")
    assert g.fix_type == 3 and g.satellites_visible == 10
    # The fix is the plant's noisy GPS at home: within a few metres of the estimate.
    assert abs(g.lat - gp.lat) * 1.11e-2 < 3.0 and abs(g.lon - gp.lon) * 0.75e-2 < 3.0
    assert abs(g.alt - gp.alt) < 5000
    assert 0 < g.eph < 65535 and 0 < g.epv < 65535
    assert g.time_usec > 0


def test_autopilot_version_on_request_with_capabilities(st: Station) -> None:
    c = st.cursor()
    ack = st.command(REQUEST_MESSAGE, MSG_AUTOPILOT_VERSION)
    assert ack.result == ACCEPTED
    v = st.wait("AUTOPILOT_VERSION", cursor=c)
    caps = v.capabilities
    for bit in (CAP_MAVLINK2, CAP_PARAM_FLOAT, CAP_MISSION_INT, CAP_COMMAND_INT,
                CAP_SET_POSITION_TARGET_LOCAL_NED):  # fmt: skip
        assert caps & bit, f"capability {bit} missing from {caps:#x}"
    # ... and none it does not have (these messages/protocols are not implemented)
    for bit in (CAP_SET_ATTITUDE_TARGET, CAP_SET_POSITION_TARGET_GLOBAL_INT, CAP_TERRAIN, CAP_FTP):
        assert not caps & bit, f"capability {bit} claimed in {caps:#x}"
    # The same request as COMMAND_INT works the same.
    c = st.cursor()
    ack = st.command_int(REQUEST_MESSAGE, MSG_AUTOPILOT_VERSION)
    assert ack.result == ACCEPTED
    st.wait("AUTOPILOT_VERSION", cursor=c)


def _rate(st: Station, kind: str, seconds: float) -> float:
    c = st.cursor()
    time.sleep(seconds)
    ts = [t for t, _ in st.timed(c, kind)]
    return 0.0 if len(ts) < 2 else (len(ts) - 1) / (ts[-1] - ts[0])


def test_set_message_interval_changes_measured_rate(st: Station) -> None:
    # Streams run on the wall clock; 2 s windows give +-1 message of 20-60: 15% tolerance.
    default = _rate(st, "LOCAL_POSITION_NED", 2.0)
    assert 25.0 < default < 35.0, default
    try:
        assert st.command(SET_MESSAGE_INTERVAL, MSG_LOCAL_POSITION_NED, 100_000).result == ACCEPTED
        r = _rate(st, "LOCAL_POSITION_NED", 2.0)
        assert 8.5 < r < 11.5, f"asked 10 Hz, measured {r:.1f} Hz"
        assert st.command(SET_MESSAGE_INTERVAL, MSG_LOCAL_POSITION_NED, -1).result == ACCEPTED
        time.sleep(0.2)
        c = st.cursor()
        time.sleep(1.0)
        assert not st.since(c, "LOCAL_POSITION_NED"), "interval -1 must stop the stream"
    finally:
        assert st.command(SET_MESSAGE_INTERVAL, MSG_LOCAL_POSITION_NED, 0).result == ACCEPTED
    r = _rate(st, "LOCAL_POSITION_NED", 2.0)
    assert 25.0 < r < 35.0, f"interval 0 must restore the default, measured {r:.1f} Hz"
    # Messages it cannot stream are refused, not silently accepted.
    assert st.command(SET_MESSAGE_INTERVAL, 9999, 100_000).result == DENIED


def test_every_command_gets_exactly_one_ack(st: Station) -> None:
    c = st.cursor()
    sent = [
        (REQUEST_MESSAGE, (242.0,)),  # HOME_POSITION
        (SET_MESSAGE_INTERVAL, (33.0, 0.0)),
        (DO_SET_MODE, (CUSTOM_MODE_FLAG, 4.0, 3.0)),  # AUTO.LOITER: accepted
        (NAV_LAND, ()),  # denied: not flying
        (NAV_TAKEOFF, (0, 0, 0, math.nan, math.nan, math.nan, math.nan)),  # denied: disarmed
        (MAV_CMD_USER_2, ()),  # unsupported
        (MAV_CMD_GET_MESSAGE_INTERVAL, (32.0,)),
    ]
    for cmd, params in sent:
        st.command_long(cmd, *params)
        time.sleep(0.05)
    time.sleep(1.5)
    acks = st.since(c, "COMMAND_ACK")
    for cmd, _ in sent:
        mine = [a for a in acks if a.command == cmd]
        assert len(mine) == 1, f"command {cmd}: {len(mine)} COMMAND_ACKs"
        a = mine[0]
        assert a.target_system == st.sysid and a.target_component == st.compid, a
    assert len(acks) == len(sent), [a.command for a in acks]


def test_retransmission_is_acked_without_running_twice(st: Station) -> None:
    c = st.cursor()
    st.command_long(REQUEST_MESSAGE, MSG_AUTOPILOT_VERSION, confirmation=0)
    time.sleep(0.3)
    st.command_long(REQUEST_MESSAGE, MSG_AUTOPILOT_VERSION, confirmation=1)  # "ack lost"
    time.sleep(1.0)
    acks = [a for a in st.since(c, "COMMAND_ACK") if a.command == REQUEST_MESSAGE]
    assert [a.result for a in acks] == [ACCEPTED, ACCEPTED]
    assert len(st.since(c, "AUTOPILOT_VERSION")) == 1, "the retransmission ran the command again"


def test_unknown_commands_unsupported(st: Station) -> None:
    assert st.command(MAV_CMD_USER_2, 1, 2, 3).result == UNSUPPORTED
    assert st.command(183, 1, 1500).result == UNSUPPORTED  # DO_SET_SERVO: no servos
    assert st.command_int(MAV_CMD_USER_2).result == UNSUPPORTED


def _denied_with_text(st: Station, fragment: str, send) -> None:
    c = st.cursor()
    ack = send()
    assert ack.result == DENIED, ack
    st.wait_text(fragment, c, timeout=3.0)


def test_offboard_denied_without_setpoint_stream(st: Station) -> None:
    _denied_with_text(st, "setpoint", lambda: st.set_mode(px4modes.MAIN_OFFBOARD))
    hb = st.heartbeat_now()
    assert hb.custom_mode == px4modes.lookup("AUTO.LOITER").custom_mode


def test_takeoff_denied_while_disarmed(st: Station) -> None:
    _denied_with_text(
        st, "disarmed", lambda: st.command(NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, math.nan)
    )
    assert st.latest("EXTENDED_SYS_STATE").landed_state == ON_GROUND


def test_unknown_and_unsupported_modes_denied(st: Station) -> None:
    _denied_with_text(st, "unknown mode", lambda: st.set_mode(99, 0))
    _denied_with_text(st, "unknown mode", lambda: st.set_mode(4, 77))  # AUTO sub mode 77
    _denied_with_text(st, "manual", lambda: st.set_mode(px4modes.MAIN_MANUAL))
    # A base mode without CUSTOM_MODE_ENABLED is not a PX4 mode request.
    _denied_with_text(st, "custom", lambda: st.command(DO_SET_MODE, 0, 4, 3))
    assert st.heartbeat_now().custom_mode == px4modes.lookup("AUTO.LOITER").custom_mode


def test_arm_disarm_reported_and_force_code(st: Station) -> None:
    assert st.command(ARM_DISARM, 1).result == ACCEPTED
    hb = st.wait("HEARTBEAT", lambda m: m.base_mode & ARMED_FLAG, 3)
    assert hb.system_status == 4  # MAV_STATE_ACTIVE
    assert st.command(ARM_DISARM, 0).result == ACCEPTED
    hb = st.wait("HEARTBEAT", lambda m: not m.base_mode & ARMED_FLAG, 3)
    assert hb.system_status == 3
    assert st.command(ARM_DISARM, 0.5).result == DENIED  # neither 0 nor 1


@pytest.mark.parametrize("bad", [math.nan, -1.0], ids=["nan", "negative"])
def test_bad_gain_refused_old_value_echoed(st: Station, bad: float) -> None:
    old = st.param_read("FT_K1_X").param_value
    c = st.cursor()
    pv = st.param_set("FT_K1_X", bad)
    assert pv.param_value == old, f"refused set must echo the old value, got {pv.param_value}"
    st.wait_text("FT_K1_X", c, timeout=3.0)  # the refusal says which parameter
    assert st.param_read("FT_K1_X").param_value == old


def test_good_gain_set_and_read_back(st: Station) -> None:
    old = st.param_read("FT_K1_X").param_value
    try:
        pv = st.param_set("FT_K1_X", 2.25)
        assert pv.param_value == pytest.approx(2.25) and pv.param_type == 9
        assert st.param_read("FT_K1_X").param_value == pytest.approx(2.25)
    finally:
        st.param_set("FT_K1_X", old)


def _upload(st: Station, items: list[tuple]):
    """Mission upload (MISSION_COUNT / REQUEST_INT / ITEM_INT) of (frame, command, lat, lon,
    alt[, (param1..4)]) items; returns the MISSION_ACK."""
    c = st.cursor()
    st.mav.mission_count_send(st.target, 1, len(items), 0)
    end = time.monotonic() + 10
    served = c
    while time.monotonic() < end:
        new = st.since(served)
        served += len(new)
        kinds = ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
        for m in (m for m in new if m.get_type() in kinds):
            if m.get_type() == "MISSION_ACK":
                return m
            seq = m.seq
            frame, cmd, lat, lon, alt, *more = items[seq]
            p1, p2, p3, p4 = more[0] if more else (0, 0, 0, math.nan)
            st.mav.mission_item_int_send(
                st.target, 1, seq, frame, cmd, int(seq == 0), 1, p1, p2, p3, p4,
                round(lat * 1e7), round(lon * 1e7), alt, 0,
            )  # fmt: skip
        time.sleep(0.02)
    raise TimeoutError("no MISSION_ACK")


def test_mission_with_out_of_range_item_refused(st: Station) -> None:
    gp = st.latest("GLOBAL_POSITION_INT")
    lat, lon = gp.lat * 1e-7, gp.lon * 1e-7
    c = st.cursor()
    ack = _upload(st, [
        (6, NAV_TAKEOFF, 0.0, 0.0, 2.0),
        (6, NAV_WAYPOINT, lat, lon, 5000.0),  # 5 km up: beyond every limit
        (6, NAV_LAND, 0.0, 0.0, 0.0),
    ])  # fmt: skip
    assert ack.type == mavlink.MAV_MISSION_INVALID_PARAM7 == 12, ack  # the altitude
    st.wait_text("item 1", c, timeout=3.0)
    c = st.cursor()
    ack = _upload(st, [(6, NAV_WAYPOINT, 91.0, lon, 3.0)])
    assert ack.type == mavlink.MAV_MISSION_INVALID_PARAM5_X == 10, ack  # latitude > 90
    st.wait_text("latitude", c, timeout=3.0)
    # Nothing was stored: AUTO.MISSION is refused for want of a mission.
    _denied_with_text(st, "mission", lambda: st.set_mode(4, 4))


def test_mission_without_a_position_item_finishes_at_once(st: Station) -> None:
    """Issue 17: a mission of only DO_CHANGE_SPEED (1: ground speed, 3 m/s) is accepted, and
    started armed on the ground it is over at once, as PX4 SITL answers the same mission
    (ACCEPTED, "Mission finished, landed"): no takeoff, the vehicle stays landed in its mode
    (it used to report TAKEOFF, and stay armed in it, at ground level)."""
    ack = _upload(st, [(2, DO_CHANGE_SPEED, 0.0, 0.0, 0.0, (1, 3, -1, 0))])
    assert ack.type == ACCEPTED, ack
    st.arm_when_ready()
    try:
        for start in (lambda: st.command(MISSION_START, 0, 0), lambda: st.set_mode(4, 4)):
            c = st.cursor()
            assert start().result == ACCEPTED
            st.wait_text("Mission finished, landed", c, 5)
            # the next few landed-state reports (simulated time goes on): still on the ground
            for _ in range(3):
                m = st.wait("EXTENDED_SYS_STATE", lambda m: True, 5, st.cursor())
                assert m.landed_state == ON_GROUND, m
            assert not any("Mission started" in m.text for m in st.since(c, "STATUSTEXT"))
            assert st.heartbeat_now().custom_mode == px4modes.lookup("AUTO.LOITER").custom_mode
    finally:
        assert st.command(ARM_DISARM, 0).result == ACCEPTED
        c = st.cursor()
        st.mav.mission_clear_all_send(st.target, 1, 0)  # the module's next tests: no mission
        st.wait("MISSION_ACK", lambda m: m.type == ACCEPTED, 5, c)
