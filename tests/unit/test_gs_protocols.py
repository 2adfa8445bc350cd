"""gs's protocol state machines against a small fake vehicle (pymavlink on loopback).

The fake vehicle misbehaves on purpose (drops the first command or request, rejects,
stays silent) to prove the client's retries, timeouts and rejection paths.
"""

from __future__ import annotations

import math
import os
import socket
import threading
import time

os.environ["MAVLINK20"] = "1"

import pytest
from pymavlink import mavutil

from groundstation import commands, mission, params
from groundstation.link import (
    GsError,
    NoVehicle,
    Rejected,
    VehicleLink,
    fallback_url,
    resolve_url,
)
from quadsil import px4modes
from quadsil.frames import GeoOrigin
from tests.conftest import free_udp_port

HOME = GeoOrigin(47.397742, 8.545594, 488.0)


class FakeVehicle:
    """Sends HEARTBEAT at 5 Hz to gs's udpin port; every received message goes to handler."""

    def __init__(self, port: int, handler, sysid: int = 1) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=sysid, source_component=1, dialect="common"
        )
        self.mav = self.conn.mav
        self.handler = handler
        self.received: list = []
        self.custom_mode = px4modes.lookup("AUTO.LOITER").custom_mode
        self.base_mode = 1
        self.state: dict = {}
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                self.mav.heartbeat_send(2, 12, self.base_mode, self.custom_mode, 3)
                next_hb = now + 0.2
            m = self.conn.recv_msg()
            if m is None:
                self.conn.select(0.01)
                continue
            if m.get_type() in ("BAD_DATA", "HEARTBEAT"):
                continue
            self.received.append(m)
            self.handler(self, m)

    def of(self, kind: str) -> list:
        return [m for m in self.received if m.get_type() == kind]

    def close(self) -> None:
        self._stop.set()
        self._t.join(2)
        self.conn.close()


@pytest.fixture
def pair():
    """(make(handler) -> (link, vehicle)); both closed at the end."""
    made = []

    def make(handler, timeout_s: float = 3.0):
        port = free_udp_port()
        link = VehicleLink(f"udpin:127.0.0.1:{port}", 1, timeout_s, fallback=False)
        veh = FakeVehicle(port, handler)
        made.append((link, veh))
        link.wait_heartbeat(3.0)
        return link, veh

    yield make
    for link, veh in made:
        veh.close()
        link.close()


# --- command protocol ----------------------------------------------------------------------
def test_command_resent_with_incremented_confirmation(pair) -> None:
    def h(v, m):
        if m.get_type() == "COMMAND_LONG" and m.confirmation >= 1:  # the first one is "lost"
            v.mav.command_ack_send(m.command, 0, 0, 0, 255, 190)

    link, veh = pair(h)
    res = link.command_long(400, [1], ack_timeout_s=0.3)
    assert res.ok and res.attempts == 2
    assert [m.confirmation for m in veh.of("COMMAND_LONG")] == [0, 1]


def test_in_progress_waits_without_resending(pair) -> None:
    def h(v, m):
        if m.get_type() == "COMMAND_LONG":
            v.mav.command_ack_send(m.command, 5, 50, 0, 255, 190)  # IN_PROGRESS
            threading.Timer(
                0.6, lambda: v.mav.command_ack_send(m.command, 0, 0, 0, 255, 190)
            ).start()

    link, veh = pair(h)
    res = link.command_long(22, ack_timeout_s=0.3)
    assert res.ok
    assert len(veh.of("COMMAND_LONG")) == 1  # 0.6 s > 0.3 s ack timeout, yet no re-send


def test_rejection_carries_the_vehicles_reason(pair) -> None:
    def h(v, m):
        if m.get_type() == "COMMAND_LONG":
            v.mav.command_ack_send(m.command, 2, 0, 0, 255, 190)  # DENIED
            v.mav.statustext_send(4, b"Arming denied: estimator not ready")

    link, _ = pair(h)
    res = link.command_long(400, [1])
    assert res.result_name == "DENIED"
    with pytest.raises(Rejected, match="estimator not ready"):
        link.require(res, "arm")


def test_silent_vehicle_times_out_within_budget(pair) -> None:
    link, veh = pair(lambda v, m: None, timeout_s=1.5)
    t0 = time.monotonic()
    with pytest.raises(NoVehicle, match="no COMMAND_ACK"):
        link.command_long(400, [1], ack_timeout_s=0.4, retries=10)
    dt = time.monotonic() - t0
    assert 1.4 < dt < 2.0, dt  # bounded by --timeout, not by retries x ack timeout
    assert len(veh.of("COMMAND_LONG")) == 4  # 1.5 s / 0.4 s: 4 attempts


def test_no_vehicle_at_all() -> None:
    port = free_udp_port()
    link = VehicleLink(f"udpin:127.0.0.1:{port}", 1, 0.5, fallback=False)
    t0 = time.monotonic()
    try:
        with pytest.raises(NoVehicle, match="no vehicle heartbeat"):
            link.wait_heartbeat()
    finally:
        link.close()
    assert time.monotonic() - t0 < 1.0


def test_taken_port_falls_back_to_the_vehicles_gcs_port() -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as pymavlink binds
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    try:
        url, note = resolve_url(f"udpin:127.0.0.1:{port}", 3)
        assert url == fallback_url(3) == "udpout:127.0.0.1:18572"
        assert note and "taken" in note
        with pytest.raises(GsError, match="taken"):
            resolve_url(f"udpin:127.0.0.1:{port}", 1, fallback=False)
    finally:
        s.close()
    assert resolve_url(f"udpin:127.0.0.1:{port}", 1) == (f"udpin:127.0.0.1:{port}", None)


def test_goto_sends_global_position_from_home(pair) -> None:
    def h(v, m):
        if m.get_type() == "COMMAND_LONG" and m.command == 512:
            v.mav.command_ack_send(512, 0, 0, 0, 255, 190)
            v.mav.home_position_send(
                474_000_000, 85_000_000, 500_000, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0
            )
        elif m.get_type() == "COMMAND_INT":
            v.mav.command_ack_send(m.command, 0, 0, 0, 255, 190)

    link, veh = pair(h)
    commands.goto(link, 10.0, -5.0, 3.0, 90.0)
    (ci,) = veh.of("COMMAND_INT")
    assert ci.command == 192 and ci.frame == 0 and ci.param2 == 1
    assert ci.param4 == pytest.approx(math.pi / 2)
    north, east, down = GeoOrigin(47.4, 8.5, 500.0).geodetic_to_ned(ci.x * 1e-7, ci.y * 1e-7, ci.z)
    # degE7 quantisation: 1e-7 deg of latitude is 1.1 cm
    assert (north, east, down) == pytest.approx((10.0, -5.0, -3.0), abs=0.02)


def test_set_mode_encodes_px4_modes_and_checks_heartbeat(pair) -> None:
    def h(v, m):
        if m.get_type() == "COMMAND_LONG" and m.command == 176:
            v.custom_mode = px4modes.from_set_mode(m.param2, m.param3).custom_mode
            v.mav.command_ack_send(176, 0, 0, 0, 255, 190)

    link, veh = pair(h)
    commands.set_mode(link, "hold")
    commands.set_mode(link, "AUTO.TRAJECTORY")
    a, b = veh.of("COMMAND_LONG")
    assert (a.param1, a.param2, a.param3) == (1, 4, 3)
    assert (b.param2, b.param3) == (4, 32)


# --- parameter protocol --------------------------------------------------------------------
def _param_vehicle(store: dict[str, float], drop_index: set[int] | None = None):
    names = sorted(store)
    drop = set(drop_index or ())

    def send(v, i):
        v.mav.param_value_send(names[i].encode(), store[names[i]], 9, len(names), i)

    def h(v, m):
        k = m.get_type()
        if k == "PARAM_REQUEST_LIST":
            for i in range(len(names)):
                if i not in drop:
                    send(v, i)
            drop.clear()  # lost once only
        elif k == "PARAM_REQUEST_READ":
            pid = m.param_id.rstrip("\x00") if isinstance(m.param_id, str) else ""
            i = names.index(pid) if pid in names else m.param_index
            if 0 <= i < len(names):
                send(v, i)
        elif k == "PARAM_SET":
            pid = m.param_id.rstrip("\x00")
            if math.isfinite(m.param_value) and m.param_value >= 0:
                store[pid] = m.param_value
            send(v, names.index(pid))  # always answered, old value when refused

    return h


def test_param_list_recovers_lost_values(pair) -> None:
    store = {f"P_{i:02d}": float(i) for i in range(20)}
    link, veh = pair(_param_vehicle(store, drop_index={3, 11}))
    got = params.list_all(link, timeout_s=5.0)
    assert got == pytest.approx(store)
    reads = veh.of("PARAM_REQUEST_READ")
    assert sorted(m.param_index for m in reads) == [3, 11]


def test_param_set_get_and_refusal(pair, tmp_path) -> None:
    store = {"MIS_TAKEOFF_ALT": 2.5, "FT_K1": 1.0}
    link, _ = pair(_param_vehicle(store))
    assert params.get(link, "MIS_TAKEOFF_ALT") == pytest.approx(2.5)
    assert params.set_(link, "MIS_TAKEOFF_ALT", 4.0) == pytest.approx(4.0)
    with pytest.raises(Rejected, match="keeps 1"):
        params.set_(link, "FT_K1", -3.0)
    with pytest.raises(Rejected):
        params.set_(link, "FT_K1", math.nan)
    f = tmp_path / "p.params"
    params.save(params.list_all(link), f)
    assert params.parse_file(f) == pytest.approx({"FT_K1": 1.0, "MIS_TAKEOFF_ALT": 4.0})


def test_integer_params_travel_bytewise(pair, tmp_path) -> None:
    """PX4's INT32 parameters: the int's bytes in the float field, both directions."""
    import struct

    state = {"v": 2}

    def enc(i: int) -> float:
        return struct.unpack("<f", struct.pack("<i", i))[0]

    def h(v, m):
        if m.get_type() == "PARAM_REQUEST_READ":
            v.mav.param_value_send(b"EKF_CHOICE", enc(state["v"]), 6, 1, 0)
        elif m.get_type() == "PARAM_SET":
            assert m.param_type == 6
            state["v"] = struct.unpack("<i", struct.pack("<f", m.param_value))[0]
            v.mav.param_value_send(b"EKF_CHOICE", enc(state["v"]), 6, 1, 0)

    link, veh = pair(h)
    assert params.get(link, "EKF_CHOICE") == 2.0
    assert params.set_(link, "EKF_CHOICE", 7) == 7.0 and state["v"] == 7
    assert veh.of("PARAM_SET")[0].param_type == 6
    with pytest.raises(GsError, match="integer"):
        params.set_(link, "EKF_CHOICE", 1.5)
    f = tmp_path / "p.params"
    params.save({"EKF_CHOICE": 7.0}, f, types=link.param_types)
    assert f.read_text().splitlines()[-1] == "1\t1\tEKF_CHOICE\t7\t6"


def test_param_names_and_files_are_checked(tmp_path) -> None:
    with pytest.raises(GsError, match="16"):
        params.check_name("A_NAME_LONGER_THAN_16")
    f = tmp_path / "bad.params"
    f.write_text("FT_K1 = 2\nMIS_TAKEOFF_ALT = two\n")
    with pytest.raises(GsError, match=r"bad.params:2: MIS_TAKEOFF_ALT"):
        params.parse_file(f)


# --- mission protocol ----------------------------------------------------------------------
def _mission_vehicle(lose_first_request: bool = False, nack: int | None = None):
    st = {"items": {}, "count": 0, "lost": not lose_first_request}

    def h(v, m):
        k = m.get_type()
        if k == "MISSION_COUNT":
            st["count"], st["items"] = m.count, {}
            if not st["lost"]:
                st["lost"] = True  # our request 0 is "lost": the client must re-send the count
                return
            v.mav.mission_request_int_send(255, 190, 0, 0)
        elif k == "MISSION_ITEM_INT":
            if nack is not None and m.seq == 1:
                v.mav.mission_ack_send(255, 190, nack, 0)
                return
            st["items"][m.seq] = m
            if m.seq + 1 < st["count"]:
                v.mav.mission_request_int_send(255, 190, m.seq + 1, 0)
            else:
                v.mav.mission_ack_send(255, 190, 0, 0)
        elif k == "MISSION_REQUEST_LIST":
            v.mav.mission_count_send(255, 190, len(st["items"]), 0)
        elif k == "MISSION_REQUEST_INT":
            it = st["items"][m.seq]
            v.mav.mission_item_int_send(
                255, 190, it.seq, it.frame, it.command, 0, 1,
                it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, 0,
            )  # fmt: skip
        elif k == "MISSION_CLEAR_ALL":
            st["items"] = {}
            v.mav.mission_ack_send(255, 190, 0, 0)

    return h, st


def test_mission_upload_retries_download_and_clear(pair, tmp_path) -> None:
    h, st = _mission_vehicle(lose_first_request=True)
    link, veh = pair(h)
    wp = tmp_path / "wp.txt"
    wp.write_text("# north east up\n0 0 5\n10, 0, 5\n10 10 6 90\n")
    items = mission.waypoints_from_neu(mission.parse_waypoints(wp), HOME)
    mission.upload(link, items)
    assert len(veh.of("MISSION_COUNT")) == 2  # re-sent after the silence
    assert sorted(st["items"]) == [0, 1, 2]
    n, e, d = HOME.geodetic_to_ned(
        st["items"][2].x * 1e-7, st["items"][2].y * 1e-7, st["items"][2].z
    )
    assert (n, e, -d) == pytest.approx((10.0, 10.0, 6.0), abs=0.02)
    assert st["items"][2].param4 == 90.0
    back = mission.download(link)
    assert [it.command for it in back] == [16, 16, 16]
    assert back[1].lat_deg == pytest.approx(items[1].lat_deg, abs=1e-7)
    out = tmp_path / "back.wpl"
    mission.write_wpl(back, out)
    again = mission.parse_waypoints(out)
    assert [round(i.alt_m, 3) for i in again] == [round(i.alt_m, 3) for i in back]
    mission.clear(link)
    assert st["items"] == {}


def test_mission_rejection_names_the_reason(pair) -> None:
    h, _ = _mission_vehicle(nack=5)
    link, _ = pair(h)
    items = mission.waypoints_from_neu([(0, 0, 5), (1, 0, 5)], HOME)
    with pytest.raises(Rejected, match="INVALID"):
        mission.upload(link, items)


@pytest.mark.parametrize(
    "text, match",
    [
        ("", "no waypoints"),
        ("1 2\n", r"wp.txt:1: expected"),
        ("1 2 3\n4 five 6\n", r"wp.txt:2: not a number"),
        ("1 2 nan\n", "finite"),
        ("QGC WPL 110\n0\t1\t0\t16\n", "12 fields"),
    ],
)
def test_bad_waypoint_files(tmp_path, text, match) -> None:
    f = tmp_path / "wp.txt"
    f.write_text(text)
    with pytest.raises(GsError, match=match):
        mission.parse_waypoints(f)


def test_trajectory_request_params() -> None:
    p = commands.TrajectoryRequest("circle", size_m=2.0, origin_neu_m=(1.0, None, 8.0)).params()
    assert p[0] == 1 and p[1] == 2.0 and math.isnan(p[2]) and math.isnan(p[3])
    assert p[4] == 1.0 and math.isnan(p[5]) and p[6] == 8.0
    with pytest.raises(GsError, match="unknown trajectory 'spiral'"):
        commands.TrajectoryRequest("spiral").params()


def test_sys_status_health_names_unhealthy_subsystems() -> None:
    from pymavlink.dialects.v20 import common

    gyro, gps, prearm = 1, 32, 1 << 28
    msg = common.MAVLink_sys_status_message(
        gyro | gps | prearm, gyro | gps | prearm, gyro, 120, 16800, -1, 95, 0, 0, 0, 0, 0, 0
    )
    h = commands.sys_health(msg)
    assert h["unhealthy"] == ["gps"] and h["prearm_ok"] is False
    assert h["voltage_v"] == 16.8 and h["remaining_pct"] == 95 and h["load_pct"] == 12.0


@pytest.mark.parametrize(
    "args",
    [["goto", "-5", "-2", "3", "--yaw", "-90"], ["param", "set", "MIS_TAKEOFF_ALT", "-1"]],
)
def test_negative_numbers_are_values_not_options(args) -> None:
    from typer.testing import CliRunner

    from groundstation.cli import app

    link = f"udpin:127.0.0.1:{free_udp_port()}"
    r = CliRunner().invoke(app, ["--link", link, "--timeout", "0.3", *args])
    assert r.exit_code == 1, r.output  # parsed (2 would be a usage error); no vehicle there
    assert "no vehicle heartbeat" in r.output


def test_takeoff_done_even_when_the_climb_falls_between_heartbeats(pair) -> None:
    """The fake vehicle's heartbeats never show AUTO.TAKEOFF: it is in the air and holding
    by the next one. Without EXTENDED_SYS_STATE in air, the wait times out instead."""
    link, veh = pair(lambda v, m: None)
    veh.base_mode = 1 | 128  # armed, AUTO.LOITER
    with pytest.raises(GsError, match="takeoff not finished"):
        commands.wait_takeoff_done(link, 0.6)  # on the ground: no extended state in air
    veh.mav.extended_sys_state_send(0, 2)  # MAV_LANDED_STATE_IN_AIR
    t0 = time.monotonic()
    commands.wait_takeoff_done(link, 2.0)
    assert time.monotonic() - t0 < 0.5  # the next heartbeat (5 Hz) ends it
