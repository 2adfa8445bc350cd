"""Parameter and mission protocol servers against a pymavlink client over loopback UDP.

The servers run in this process behind the real GCS endpoint (Link + GcsEndpoint); the test
plays the ground station field by field.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable

import pytest
from pymavlink import mavutil

from autopilot.control.params import load_params as load_control
from autopilot.flight import mission as ms
from autopilot.mavlink.gcs import GcsEndpoint
from autopilot.mavlink.link import Link
from autopilot.mavlink.mission_server import MissionServer
from autopilot.mavlink.param_table import MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32
from autopilot.mavlink.params_server import ParamServer, ParamStore
from autopilot.params import load_params
from quadsil.frames import GeoOrigin

HOME = GeoOrigin()
M = mavutil.mavlink


class Rig:
    """Server side (Link, GcsEndpoint, servers) and a client connection, pumped together."""

    def __init__(self, port: int, flying: bool = False, **mission_kw) -> None:
        self.link = Link(f"udpin:127.0.0.1:{port}", 1, 1, "gcs")
        self.ep = GcsEndpoint(self.link)
        self.store = ParamStore(load_params(None), load_control())
        self.flying = flying
        self.params = ParamServer(self.store, flying=lambda: self.flying)
        self.missions_seen: list = []
        self.mission = MissionServer(
            lambda: self.store.autopilot,
            lambda: HOME,
            on_mission=lambda items, plan: self.missions_seen.append((items, plan)),
            **mission_kw,
        )
        self.client = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=255, source_component=190, dialect="common"
        )
        self.cm = self.client.mav
        self.cm.heartbeat_send(6, 8, 0, 0, 0)  # the udpin side learns where we are
        self.collect(lambda ms_: self.link.received > 0, timeout=2.0)

    def close(self) -> None:
        self.link.close()
        self.client.close()

    def step(self) -> list:
        now = time.monotonic()
        for m in self.link.recv_all():
            if not self.params.handle(m, self.ep):
                self.mission.handle(m, self.ep, now)
        self.params.tick(now)
        self.mission.tick(now)
        out = []
        while (m := self.client.recv_match(blocking=False)) is not None:
            if m.get_type() != "BAD_DATA":
                out.append(m)
        return out

    def collect(self, done: Callable[[list], bool], timeout: float = 2.0) -> list:
        """Pump until done(messages so far) or timeout; every message the client got."""
        got: list = []
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            got += self.step()
            if done(got):
                return got
            time.sleep(0.0005)
        return got

    def of(self, got: list, t: str) -> list:
        return [m for m in got if m.get_type() == t]

    def wait(self, t: str, timeout: float = 2.0, **fields):
        def match(m) -> bool:
            return m.get_type() == t and all(getattr(m, k) == v for k, v in fields.items())

        got = self.collect(lambda g: any(match(m) for m in g), timeout)
        hits = [m for m in got if match(m)]
        assert hits, f"no {t} {fields} in {[m.get_type() for m in got]}"
        return hits[0], got


@pytest.fixture
def rig(udp_port):
    r = Rig(udp_port)
    yield r
    r.close()


def texts(got: list) -> list[str]:
    return [m.text for m in got if m.get_type() == "STATUSTEXT"]


def more(rig: Rig, got: list, done: Callable[[list], bool], timeout: float = 1.0) -> list:
    """`got` plus what arrives until done(all of it)."""
    if done(got):
        return got
    return got + rig.collect(lambda g: done(got + g), timeout)


# --- parameters -------------------------------------------------------------------------------


def test_request_list_streams_every_parameter_paced(rig):
    n = len(rig.store)
    t0 = time.monotonic()
    rig.cm.param_request_list_send(1, 1)
    got = rig.collect(lambda g: len(rig.of(g, "PARAM_VALUE")) >= n, timeout=5.0)
    elapsed = time.monotonic() - t0
    pv = rig.of(got, "PARAM_VALUE")
    assert len(pv) == n
    assert sorted(m.param_index for m in pv) == list(range(n))
    assert {m.param_count for m in pv} == {n}
    assert [m.param_id for m in pv] == rig.store.names()
    for m in pv:
        d = rig.store.definition(m.param_id)
        assert m.param_type == d.mav_type
        v = m.param_value
        if d.mav_type == MAV_PARAM_TYPE_INT32:
            (v,) = struct.unpack("<i", struct.pack("<f", v))
        assert v == pytest.approx(rig.store.get(d.name), rel=1e-6)
    # 200/s: n messages take (n - 1) / 200 s at least; a burst would take a few ms
    assert elapsed >= 0.9 * (n - 1) / 200.0


def test_read_by_name_and_index_16_char_name(rig):
    rig.cm.param_request_read_send(1, 1, b"MPC_Z_VEL_MAX_UP", -1)
    m, _ = rig.wait("PARAM_VALUE")
    assert m.param_id == "MPC_Z_VEL_MAX_UP" and len(m.param_id) == 16
    assert m.param_value == pytest.approx(1.0) and m.param_type == MAV_PARAM_TYPE_REAL32
    i = rig.store.index("FT_K2_Z")
    rig.cm.param_request_read_send(1, 1, b"", i)
    m, _ = rig.wait("PARAM_VALUE")
    assert (m.param_id, m.param_index) == ("FT_K2_Z", i) and m.param_value == pytest.approx(4.0)


def test_read_unknown_name_gets_statustext_only(rig):
    rig.cm.param_request_read_send(1, 1, b"NO_SUCH", -1)
    got = rig.collect(lambda g: bool(texts(g)), 1.0)
    assert any("NO_SUCH" in t for t in texts(got)) and not rig.of(got, "PARAM_VALUE")


def test_set_accepted_echoes_new_value(rig):
    changed = []
    rig.store.on_change(lambda a, c, n: changed.append((n, c.ft.k1[0])))
    rig.cm.param_set_send(1, 1, b"FT_K1_X", 3.5, MAV_PARAM_TYPE_REAL32)
    m, got = rig.wait("PARAM_VALUE")
    assert (m.param_id, m.param_value, m.param_type) == ("FT_K1_X", 3.5, MAV_PARAM_TYPE_REAL32)
    assert m.param_index == rig.store.index("FT_K1_X") and m.param_count == len(rig.store)
    assert rig.store.control.ft.k1[0] == 3.5 and changed == [("FT_K1_X", 3.5)]
    assert not texts(got)


@pytest.mark.parametrize("bad", [-1.0, math.nan, math.inf])
def test_set_refused_echoes_old_value_and_statustext(rig, bad):
    rig.cm.param_set_send(1, 1, b"FT_K1_X", bad, MAV_PARAM_TYPE_REAL32)
    m, got = rig.wait("PARAM_VALUE")
    got = more(rig, got, lambda g: bool(texts(g)))
    assert (m.param_id, m.param_value) == ("FT_K1_X", 2.0)
    assert rig.store.control.ft.k1[0] == 2.0 and rig.params.refused == 1
    (t,) = texts(got)
    assert t.startswith("FT_K1_X:") and ("must be > 0" in t or "finite" in t)


def test_set_unknown_name_statustext_no_value(rig):
    rig.cm.param_set_send(1, 1, b"NOT_A_PARAM", 1.0, MAV_PARAM_TYPE_REAL32)
    got = rig.collect(lambda g: bool(texts(g)), 1.0)
    assert any("NOT_A_PARAM" in t for t in texts(got)) and not rig.of(got, "PARAM_VALUE")


def test_set_enum_bytewise_and_cast(rig):
    two = struct.unpack("<f", struct.pack("<i", 2))[0]
    rig.cm.param_set_send(1, 1, b"QS_CTRL", two, MAV_PARAM_TYPE_INT32)
    m, _ = rig.wait("PARAM_VALUE")
    assert m.param_type == MAV_PARAM_TYPE_INT32
    assert struct.pack("<f", m.param_value) == struct.pack("<i", 2)
    assert rig.store.autopilot.controller.name == "smc"
    rig.cm.param_set_send(1, 1, b"QS_CTRL", 1.0, MAV_PARAM_TYPE_INT32)  # a casting client
    rig.wait("PARAM_VALUE")
    assert rig.store.autopilot.controller.name == "pid"


def test_not_in_flight_refused_while_flying(rig):
    rig.flying = True
    rig.cm.param_set_send(1, 1, b"QS_CTRL", 1.0, MAV_PARAM_TYPE_INT32)
    m, got = rig.wait("PARAM_VALUE")
    got = more(rig, got, lambda g: bool(texts(g)))
    assert m.param_value == 0.0 and rig.store.autopilot.controller.name == "ft"
    assert any("in flight" in t for t in texts(got))
    rig.cm.param_set_send(1, 1, b"FT_K2_X", 4.5, MAV_PARAM_TYPE_REAL32)  # a gain: fine
    m, _ = rig.wait("PARAM_VALUE", param_id="FT_K2_X")
    assert m.param_value == 4.5


def test_other_target_ignored(rig):
    rig.cm.param_set_send(42, 1, b"FT_K1_X", 3.0, MAV_PARAM_TYPE_REAL32)
    rig.cm.param_set_send(1, 99, b"FT_K1_X", 3.0, MAV_PARAM_TYPE_REAL32)
    got = rig.collect(lambda g: False, 0.3)
    assert not rig.of(got, "PARAM_VALUE") and rig.store.control.ft.k1[0] == 2.0
    rig.cm.param_set_send(0, 0, b"FT_K1_X", 3.0, MAV_PARAM_TYPE_REAL32)  # broadcast
    m, _ = rig.wait("PARAM_VALUE")
    assert m.param_value == 3.0


# --- missions ---------------------------------------------------------------------------------


def geo(north_m: float, east_m: float) -> tuple[int, int]:
    lat, lon, _ = HOME.ned_to_geodetic(north_m, east_m, 0.0)
    return round(lat * 1e7), round(lon * 1e7)


REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def standard_items() -> list[tuple]:
    """(frame, command, p1, p2, p3, p4, x, y, z) of takeoff + 3 waypoints + land."""
    return [
        (REL, 22, 0.0, 0.0, 0.0, math.nan, *geo(0, 0), 3.0),
        (REL, 16, 0.0, 0.5, 0.0, math.nan, *geo(5, 0), 3.0),
        (REL, 16, 1.0, 0.5, 0.0, 90.0, *geo(5, 5), 4.0),
        (REL, 16, 0.0, 0.5, 0.0, math.nan, *geo(0, 5), 4.0),
        (REL, 21, 0.0, 0.0, 0.0, math.nan, 0, 0, 0.0),
    ]


def send_int(rig: Rig, seq: int, it: tuple, mtype: int = 0) -> None:
    f, c, p1, p2, p3, p4, x, y, z = it
    rig.cm.mission_item_int_send(1, 1, seq, f, c, int(seq == 0), 1, p1, p2, p3, p4, x, y, z, mtype)


def upload(rig: Rig, items: list[tuple], sender=send_int):
    """Answer each request; returns the final MISSION_ACK and everything received."""
    rig.cm.mission_count_send(1, 1, len(items), 0)
    all_got: list = []
    while True:
        got = rig.collect(
            lambda g: bool(rig.of(g, "MISSION_ACK") or rig.of(g, "MISSION_REQUEST_INT"))
        )
        all_got += got
        acks = rig.of(got, "MISSION_ACK")
        if acks:
            all_got = more(rig, all_got, lambda g: bool(texts(g)))
            return acks[0], all_got
        req = rig.of(got, "MISSION_REQUEST_INT")
        assert req, "no request and no ack"
        assert (req[0].target_system, req[0].target_component) == (255, 190)
        sender(rig, req[0].seq, items[req[0].seq])


def test_upload_download_round_trip(rig):
    items = standard_items()
    ack, got = upload(rig, items)
    assert ack.type == M.MAV_MISSION_ACCEPTED and ack.mission_type == 0
    assert (ack.target_system, ack.target_component) == (255, 190)
    assert [m.seq for m in rig.of(got, "MISSION_REQUEST_INT")] == [0, 1, 2, 3, 4]
    assert rig.mission.count == 5 and len(rig.missions_seen) == 1
    plan = rig.missions_seen[0][1]
    assert plan.takeoff_seq == 0 and plan.point_seqs == (1, 2, 3) and plan.land_seq == 4
    assert plan.points_enu[1] == pytest.approx((5.0, 5.0, 4.0), abs=0.01)

    rig.cm.mission_request_list_send(1, 1, 0)
    cnt, _ = rig.wait("MISSION_COUNT")
    assert (cnt.count, cnt.mission_type) == (5, 0)
    for seq, it in enumerate(items):
        rig.cm.mission_request_int_send(1, 1, seq, 0)
        m, _ = rig.wait("MISSION_ITEM_INT", seq=seq)
        f, c, p1, p2, p3, p4, x, y, z = it
        assert (m.frame, m.command, m.x, m.y, m.autocontinue) == (f, c, x, y, 1)
        assert m.current == int(seq == 0) and m.z == pytest.approx(z)
        for got_p, want in zip(
            (m.param1, m.param2, m.param3, m.param4), (p1, p2, p3, p4), strict=True
        ):
            assert (math.isnan(got_p) and math.isnan(want)) or got_p == pytest.approx(want)
    # the legacy float request gets a MISSION_ITEM in degrees
    rig.cm.mission_request_send(1, 1, 2, 0)
    m, _ = rig.wait("MISSION_ITEM", seq=2)
    assert m.x == pytest.approx(items[2][6] / 1e7, abs=4e-6)  # float32: 2^-18 deg at 47 deg
    rig.cm.mission_ack_send(1, 1, 0, 0)


def test_nan_latitude_refused_param5_old_mission_kept(rig):
    ack, _ = upload(rig, standard_items())
    assert ack.type == M.MAV_MISSION_ACCEPTED

    def send_float(rig, seq, it):
        f, c, p1, p2, p3, p4, x, y, z = it
        lat = math.nan if seq == 2 else x / 1e7
        rig.cm.mission_item_send(1, 1, seq, f, c, 0, 1, p1, p2, p3, p4, lat, y / 1e7, z, 0)

    ack, got = upload(rig, standard_items()[:3], send_float)
    assert ack.type == M.MAV_MISSION_INVALID_PARAM5_X
    assert any(t.startswith("item 2") for t in texts(got))
    assert rig.mission.count == 5 and len(rig.missions_seen) == 1  # the old mission stays


def test_unsupported_command_refused(rig):
    items = standard_items()
    items[1] = (REL, 183, 1.0, 1500.0, 0.0, 0.0, 0, 0, 0.0)  # DO_SET_SERVO
    ack, got = upload(rig, items)
    assert ack.type == M.MAV_MISSION_UNSUPPORTED and rig.mission.count == 0
    assert any("183" in t for t in texts(got))


def test_out_of_fence_and_too_high_refused(rig):
    far = [(REL, 16, 0.0, 0.0, 0.0, math.nan, *geo(150, 0), 3.0)]
    ack, got = upload(rig, far)
    assert ack.type == M.MAV_MISSION_INVALID and any("from home" in t for t in texts(got))
    high = [(REL, 16, 0.0, 0.0, 0.0, math.nan, *geo(1, 0), 500.0)]
    ack, _ = upload(rig, high)
    assert ack.type == M.MAV_MISSION_INVALID_PARAM7


def test_lost_request_is_retried(udp_port):
    rig = Rig(udp_port, timeout_s=0.2, retries=3)
    try:
        items = standard_items()
        rig.cm.mission_count_send(1, 1, len(items), 0)
        rig.wait("MISSION_REQUEST_INT", seq=0)
        send_int(rig, 0, items[0])
        rig.wait("MISSION_REQUEST_INT", seq=1)
        t_first = time.monotonic()  # ... and this request is "lost": no answer
        rig.wait("MISSION_REQUEST_INT", seq=1)
        waited = time.monotonic() - t_first
        assert 0.15 <= waited <= 1.0
        send_int(rig, 1, items[1])
        for seq in range(2, len(items)):
            rig.wait("MISSION_REQUEST_INT", seq=seq)
            send_int(rig, seq, items[seq])
        ack, _ = rig.wait("MISSION_ACK")
        assert ack.type == M.MAV_MISSION_ACCEPTED and rig.mission.count == 5
    finally:
        rig.close()


def test_silent_client_upload_cancelled_after_retries(udp_port):
    rig = Rig(udp_port, timeout_s=0.1, retries=2)
    try:
        rig.cm.mission_count_send(1, 1, 3, 0)
        ack, got = rig.wait("MISSION_ACK", timeout=2.0)
        assert ack.type == M.MAV_MISSION_OPERATION_CANCELLED
        assert [m.seq for m in rig.of(got, "MISSION_REQUEST_INT")] == [0, 0, 0]  # 1 + 2 retries
        assert not rig.mission.uploading and rig.mission.timeouts == 1
    finally:
        rig.close()


def test_out_of_sequence_and_duplicate(rig):
    items = standard_items()
    rig.cm.mission_count_send(1, 1, 5, 0)
    rig.wait("MISSION_REQUEST_INT", seq=0)
    send_int(rig, 0, items[0])
    rig.wait("MISSION_REQUEST_INT", seq=1)
    send_int(rig, 0, items[0])  # a duplicate of the previous item: ignored
    got = rig.collect(lambda g: False, 0.2)
    assert not rig.of(got, "MISSION_ACK")
    send_int(rig, 3, items[3])
    ack, _ = rig.wait("MISSION_ACK")
    assert ack.type == M.MAV_MISSION_INVALID_SEQUENCE and not rig.mission.uploading


def test_too_many_items_no_space(rig):
    rig.cm.mission_count_send(1, 1, 1000, 0)
    ack, _ = rig.wait("MISSION_ACK")
    assert ack.type == M.MAV_MISSION_NO_SPACE


def test_clear_all_and_fence_rally(rig):
    upload(rig, standard_items())
    rig.cm.mission_clear_all_send(1, 1, 0)
    ack, _ = rig.wait("MISSION_ACK")
    assert ack.type == M.MAV_MISSION_ACCEPTED and rig.mission.count == 0
    assert rig.missions_seen[-1] == ((), None)
    for mtype in (M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY):
        rig.cm.mission_request_list_send(1, 1, mtype)
        cnt, _ = rig.wait("MISSION_COUNT", mission_type=mtype)
        assert cnt.count == 0
        rig.cm.mission_count_send(1, 1, 2, mtype)
        ack, _ = rig.wait("MISSION_ACK", mission_type=mtype)
        assert ack.type == M.MAV_MISSION_UNSUPPORTED
        rig.cm.mission_count_send(1, 1, 0, mtype)
        ack, _ = rig.wait("MISSION_ACK", mission_type=mtype)
        assert ack.type == M.MAV_MISSION_ACCEPTED


def test_set_current_and_item_reached(rig):
    upload(rig, standard_items())
    rig.cm.mission_set_current_send(1, 1, 2)
    cur, _ = rig.wait("MISSION_CURRENT")
    assert (cur.seq, cur.total, cur.mission_state) == (2, 5, M.MISSION_STATE_NOT_STARTED)
    rig.cm.mission_set_current_send(1, 1, 9)
    _, got = rig.wait("STATUSTEXT")
    assert rig.mission.current_seq == 2
    rig.mission.active = True
    rig.mission.item_reached(2, [rig.ep])
    reached, got = rig.wait("MISSION_ITEM_REACHED")
    got = more(rig, got, lambda g: bool(rig.of(g, "MISSION_CURRENT")))
    assert reached.seq == 2
    cur = rig.of(got, "MISSION_CURRENT")[-1]
    assert (cur.seq, cur.mission_state) == (3, M.MISSION_STATE_ACTIVE)
    rig.mission.item_reached(4, [rig.ep])
    assert rig.mission.mission_state() == M.MISSION_STATE_COMPLETE


def test_mission_item_for_other_system_ignored(rig):
    rig.cm.mission_count_send(7, 1, 2, 0)
    got = rig.collect(lambda g: False, 0.3)
    assert not rig.of(got, "MISSION_REQUEST_INT") and not rig.mission.uploading


def test_trajectory_from_the_uploaded_mission(rig):
    upload(rig, standard_items())
    mt = ms.mission_trajectory(rig.mission.plan, (0.0, 0.0, 0.0), rig.store.autopilot)
    assert mt.point_seqs == (-1, 0, 1, 2, 3) and mt.land_seq == 4
    assert mt.trajectory.sample(mt.times_s[3]).position_m == pytest.approx((5, 5, 4), abs=0.01)
