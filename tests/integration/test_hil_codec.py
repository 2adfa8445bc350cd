"""The HIL codec in-process: every encoded field's unit and frame at known, non-trivial states,
the actuator decoding, the datagram parser's handling of bad input, the latency histogram,
and the server's lockstep rules against a pymavlink peer on loopback (a thread, not a process).
"""

from __future__ import annotations

import math
import random
import socket
import threading
from dataclasses import dataclass

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from quadsil import frames, wire
from simplant import hil
from simplant.plant import Plant

pytestmark = pytest.mark.timeout(60)

HOME = frames.GeoOrigin(47.397742, 8.545594, 488.0)
G = 9.81


@dataclass
class FakeState:
    position_m: tuple = (0.0, 0.0, 0.0)
    velocity_mps: tuple = (0.0, 0.0, 0.0)
    euler_rad: tuple = (0.0, 0.0, 0.0)
    body_rate_radps: tuple = (0.0, 0.0, 0.0)
    accel_mps2: tuple = (0.0, 0.0, 0.0)


@dataclass
class FakeImu:
    accel_frd_mps2: tuple = (0.1, -0.2, -9.8)
    gyro_frd_radps: tuple = (0.01, 0.02, -0.03)
    mag_frd_gauss: tuple = (0.2, 0.01, 0.43)
    abs_pressure_hpa: float = 955.98
    diff_pressure_hpa: float = 0.0
    pressure_alt_m: float = 488.0
    temperature_c: float = 11.83
    fields_updated: int = wire.HIL_SENSOR_ACCEL | wire.HIL_SENSOR_GYRO


@dataclass
class FakeGps:
    lat_deg: float = 47.3977421
    lon_deg: float = 8.5455942
    alt_m: float = 490.123
    vel_ned_mps: tuple = (-1.0, 1.0, 0.25)
    eph_m: float = 0.3
    epv_m: float = 0.5
    fix_type: int = 3
    satellites_visible: int = 10


def parse(buf: bytes):
    rx = mavlink.MAVLink(None)
    msgs = rx.parse_buffer(buf)
    assert msgs is not None and len(msgs) == 1
    return msgs[0]


def rot_ned_frd(q):
    return np.array(frames.quat_to_rotmat(q))


# a tilted, yawed, moving, rotating, accelerating state
TILTED = FakeState(
    position_m=(10.0, -20.0, 5.0),  # ENU
    velocity_mps=(1.0, 2.0, -0.5),
    euler_rad=(0.2, -0.3, 1.0),
    body_rate_radps=(0.1, -0.2, 0.3),  # FLU
    accel_mps2=(0.5, -1.0, 2.0),
)


def test_truth_frames_and_units_at_a_tilted_moving_state():
    enc = hil.Encoder()
    t = hil.truth_from_state(TILTED, HOME, G)
    hsq = parse(enc.hil_state_quaternion(123_456, t))
    od = parse(enc.odometry(123_456, t))
    assert hsq.time_usec == od.time_usec == 123_456

    q = frames.quat_ned_frd_from_internal(TILTED.euler_rad)
    assert hsq.attitude_quaternion == pytest.approx(q, abs=1e-7)
    assert od.q == pytest.approx(q, abs=1e-7)
    r = rot_ned_frd(q)  # body FRD -> world NED

    v_ned = np.array([2.0, 1.0, 0.5])  # ENU (1, 2, -0.5) -> NED
    assert (hsq.vx, hsq.vy, hsq.vz) == (200, 100, 50)  # cm/s
    assert (od.vx, od.vy, od.vz) == pytest.approx(r.T @ v_ned, abs=1e-6)  # child frame FRD
    assert (od.x, od.y, od.z) == pytest.approx((-20.0, 10.0, -5.0), abs=1e-6)

    # body rates: FLU (p, q, r) -> FRD (p, -q, -r)
    for m in (hsq, od):
        assert (m.rollspeed, m.pitchspeed, m.yawspeed) == pytest.approx((0.1, 0.2, -0.3))

    # specific force in body FRD, mG: R^T (a - g) with g = (0, 0, +g) NED
    a_ned = np.array([-1.0, 0.5, -2.0])
    f_frd = r.T @ (a_ned - np.array([0.0, 0.0, G]))
    mg = np.array([hsq.xacc, hsq.yacc, hsq.zacc]) * 9.80665e-3
    assert mg == pytest.approx(f_frd, abs=0.6e-2)  # 1 mG quantisation

    lat, lon, _ = HOME.ned_to_geodetic(-20.0, 10.0, -5.0)
    assert (hsq.lat, hsq.lon, hsq.alt) == (round(lat * 1e7), round(lon * 1e7), 493_000)
    speed = math.sqrt(1 + 4 + 0.25) * 100
    assert hsq.true_airspeed == hsq.ind_airspeed == round(speed)

    assert od.frame_id == mavlink.MAV_FRAME_LOCAL_NED
    assert od.child_frame_id == mavlink.MAV_FRAME_BODY_FRD
    assert math.isnan(od.pose_covariance[0]) and od.pose_covariance[1:] == [0.0] * 20
    assert math.isnan(od.velocity_covariance[0])
    assert od.estimator_type == mavlink.MAV_ESTIMATOR_TYPE_MOCAP
    assert od.quality == 100 and od.reset_counter == 0


def test_hil_sensor_is_si_and_passes_fields_and_reset_bit():
    enc = hil.Encoder()
    imu = FakeImu()
    s = parse(enc.hil_sensor(2000, imu, reset=False))
    assert (s.xacc, s.yacc, s.zacc) == pytest.approx(imu.accel_frd_mps2, abs=1e-6)
    assert (s.xgyro, s.ygyro, s.zgyro) == pytest.approx(imu.gyro_frd_radps, abs=1e-7)
    assert (s.xmag, s.ymag, s.zmag) == pytest.approx(imu.mag_frd_gauss, abs=1e-7)
    assert s.abs_pressure == pytest.approx(955.98, abs=1e-4)
    assert s.pressure_alt == pytest.approx(488.0) and s.temperature == pytest.approx(11.83)
    assert s.fields_updated == imu.fields_updated
    s = parse(enc.hil_sensor(0, imu, reset=True))
    assert s.fields_updated == imu.fields_updated | wire.HIL_SENSOR_RESET


def test_hil_gps_scaling_and_course():
    enc = hil.Encoder()
    g = parse(enc.hil_gps(100_000, FakeGps()))
    assert (g.lat, g.lon, g.alt) == (473977421, 85455942, 490123)  # degE7, mm
    assert (g.vn, g.ve, g.vd) == (-100, 100, 25)  # cm/s NED
    assert g.vel == round(math.sqrt(2) * 100)  # ground speed, cm/s
    assert g.cog == 13500  # vn < 0, ve > 0: moving south-east, 135 deg, cdeg
    assert (g.eph, g.epv, g.fix_type, g.satellites_visible) == (30, 50, 3, 10)


def test_encoders_never_raise_on_a_diverged_plant():
    enc = hil.Encoder()
    nan = float("nan")
    bad = FakeState(
        position_m=(nan, 1e12, -1e12),
        velocity_mps=(1e9, nan, -1e9),
        euler_rad=(0.0, 0.0, 0.0),
        accel_mps2=(1e9, 0.0, nan),
    )
    t = hil.truth_from_state(bad, HOME, G)
    hsq = parse(enc.hil_state_quaternion(0, t))
    assert (hsq.vx, hsq.vy, hsq.vz) == (0, 32767, 32767)  # NED of ENU (1e9, nan, -1e9)
    assert parse(enc.odometry(0, t)).get_type() == "ODOMETRY"
    gps = FakeGps(lat_deg=nan, alt_m=1e20, vel_ned_mps=(1e6, 0.0, nan), eph_m=nan)
    g = parse(enc.hil_gps(0, gps))
    assert (g.lat, g.alt, g.vn, g.vd, g.eph, g.vel) == (0, 2147483647, 32767, 0, 65535, 65534)


def test_sequence_numbers_advance_per_frame():
    enc = hil.Encoder()
    frames_ = enc.step_frames(
        0, TILTED, type("F", (), {"imu": FakeImu(), "gps": FakeGps()}), HOME, G
    )
    assert [parse(b).get_type() for b in frames_] == [
        "HIL_GPS",
        "HIL_STATE_QUATERNION",
        "ODOMETRY",
        "HIL_SENSOR",
    ]
    assert [parse(b).get_seq() for b in frames_] == [0, 1, 2, 3]


@pytest.mark.parametrize(
    ("controls", "mode", "inputs", "nonfinite"),
    [
        ([0.5, 0.25, -0.5, 1.0], 128, (4.5, 2.0, 4.0, -8.0), 0),  # FRD -> FLU: y, z flip
        ([2.0, -3.0, 3.0, -1.5], 128, (9.0, -8.0, -8.0, 8.0), 0),  # clamped = saturation
        ([-0.5, 0.0, 0.0, 0.0], 128 | 64, (0.0, 0.0, 0.0, 0.0), 0),  # no negative thrust
        ([math.nan, math.inf, 0.5, -math.inf], 128, (0.0, 0.0, -4.0, 0.0), 3),
        ([1.0, 1.0, 1.0, 1.0], 64, (0.0, 0.0, 0.0, 0.0), 0),  # not armed
    ],
)
def test_decode_actuators(controls, mode, inputs, nonfinite):
    mav = mavlink.MAVLink(None)
    msg = parse(mav.hil_actuator_controls_encode(7, [*controls] + [0.0] * 12, mode, 1).pack(mav))
    a = hil.decode_actuators(msg)
    assert a.inputs == pytest.approx(inputs)
    assert a.nonfinite == nonfinite
    assert a.armed == bool(mode & 128) and a.lockstep and a.time_usec == 7


def test_parser_counts_bad_input_and_keeps_good_frames():
    mav = mavlink.MAVLink(None, 1, 1)
    hb = bytes(mav.heartbeat_encode(2, 12, 0, 0, 0).pack(mav))
    p = hil.DatagramParser()
    assert [m.get_type() for m in p.parse(hb + hb)] == ["HEARTBEAT", "HEARTBEAT"]
    assert p.malformed == 0
    assert p.parse(hb[:-3]) == [] and p.malformed == 1  # truncated, dropped with its datagram
    assert len(p.parse(hb)) == 1 and p.malformed == 1  # ...and cannot swallow the next one
    corrupt = bytearray(hb)
    corrupt[12] ^= 0x55
    assert p.parse(bytes(corrupt)) == [] and p.malformed == 2  # bad CRC
    unknown = bytearray(hb)
    unknown[7:10] = b"\x11\x22\x33"  # msgid nobody knows (its CRC cannot be checked)
    assert p.parse(bytes(unknown)) == [] and p.malformed == 3
    rng = random.Random(1)
    for _ in range(2000):  # fuzz: random and mutated frames never raise
        n = rng.randrange(0, 300)
        if rng.random() < 0.5:
            data = bytes(rng.randrange(256) for _ in range(n))
        else:
            b = bytearray(hb * 2)
            for _ in range(rng.randrange(1, 4)):
                b[rng.randrange(len(b))] = rng.randrange(256)
            data = bytes(b[: rng.randrange(1, len(b) + 1)])
        p.parse(data)
    assert len(p.parse(hb)) == 1  # still parses a clean frame


def test_latency_percentiles_match_numpy():
    rng = np.random.default_rng(0)
    x = rng.gamma(3.0, 80e-6, 20_000)  # seconds
    st = hil.LatencyStats()
    for v in x:
        st.add(float(v))
    us = x * 1e6
    for p in (50, 90, 99, 99.9):
        assert st.percentile(p) == pytest.approx(
            np.percentile(us, p, method="inverted_cdf"), abs=1.0
        )
    assert st.max_us == pytest.approx(us.max())
    assert st.summary()["count"] == 20_000
    assert math.isnan(hil.LatencyStats().percentile(50))


# ---------------------------------------------------------------------------------------
# the server in-process, against a loopback peer
# ---------------------------------------------------------------------------------------
HOVER_SCENARIO = """
name = "hover-test"
[initial]
position_m = [0.0, 0.0, 0.0]
[ground]
enabled = true
"""


class Peer:
    def __init__(self, addr) -> None:
        self.addr = addr
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(5.0)
        self.mav = mavlink.MAVLink(None, 1, 1)
        self.rx = mavlink.MAVLink(None)

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)

    def hello(self) -> None:
        self.send(self.mav.heartbeat_encode(2, 12, 0, 0, 0))

    def recv_sensor(self):
        while True:
            data, _ = self.sock.recvfrom(65535)
            for m in self.rx.parse_buffer(data) or []:
                if m.get_type() == "HIL_SENSOR":
                    return m

    def answer(self, t: int, c0: float = 0.0, mode: int = 128) -> None:
        c = [c0] + [0.0] * 15
        self.send(self.mav.hil_actuator_controls_encode(t, c, mode, 1))

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def server(tmp_path):
    f = tmp_path / "hover.toml"
    f.write_text(HOVER_SCENARIO)
    threads: list[threading.Thread] = []
    servers: list[hil.HilServer] = []

    def _make(**cfg) -> hil.HilServer:
        plant = Plant.from_files(scenario=f, ideal=True)
        srv = hil.HilServer(plant, hil.HilConfig(link="udpin:127.0.0.1:0", **cfg)).open()
        servers.append(srv)
        srv.start_thread = lambda: _run(srv)  # type: ignore[attr-defined]
        srv.start_thread()
        return srv

    def _run(srv: hil.HilServer) -> threading.Thread:
        th = threading.Thread(target=srv.run, daemon=True)
        th.start()
        threads.append(th)
        return th

    yield _make
    for srv in servers:
        srv.stop()
    for th in threads:
        th.join(5)
        assert not th.is_alive(), "HilServer.run did not return after stop()"
    for srv in servers:
        srv.close()


def test_autopilot_restart_takes_over_the_lockstep(server):
    """A new peer (new port: the autopilot restarted) gets the re-sent step and continues."""
    srv = server(lockstep_timeout_s=0.1)
    a = Peer(srv.local_address)
    a.hello()
    for _ in range(10):
        s = a.recv_sensor()
        a.answer(s.time_usec)
    a.recv_sensor()  # step 10 sent; peer A dies silently here
    a.close()
    b = Peer(srv.local_address)
    # B says hello until the plant answers, as the autopilot does (every 0.5 s): a HEARTBEAT
    # takes the link over only once the old peer has been silent for the lockstep timeout.
    b.sock.settimeout(0.05)
    s = None
    for _ in range(40):
        b.hello()
        try:
            s = b.recv_sensor()
            break
        except TimeoutError:
            continue
    assert s is not None, "the restarted peer never got the link"
    b.sock.settimeout(5.0)
    assert s.time_usec == 10 * 2000
    assert not s.fields_updated & wire.HIL_SENSOR_RESET  # the plant did not restart
    b.answer(s.time_usec)
    assert b.recv_sensor().time_usec == 11 * 2000
    assert srv.counters.peer_changes == 1 and srv.counters.steps == 11
    assert srv.counters.resends >= 1
    b.close()


def test_reset_restarts_time_and_sets_the_reset_bit(server):
    srv = server(duration_s=0.01)  # 5 steps, then run() returns
    p = Peer(srv.local_address)
    p.hello()
    for _ in range(5):
        s = p.recv_sensor()
        assert bool(s.fields_updated & wire.HIL_SENSOR_RESET) == (s.time_usec == 0)
        p.answer(s.time_usec, 1.0)  # full thrust: it lifts off
    p.sock.settimeout(0.3)
    with pytest.raises(TimeoutError):
        p.recv_sensor()  # the run is over
    assert srv.counters.steps == 5 and srv.state.position_m[2] > 0.0
    srv.reset()
    assert srv.state.position_m == (0.0, 0.0, 0.0)
    srv.start_thread()  # the peer is known: streaming starts at once
    p.sock.settimeout(5.0)
    s = p.recv_sensor()
    assert s.time_usec == 0 and s.fields_updated & wire.HIL_SENSOR_RESET
    assert srv.encoder.reset_counter == 1
    p.close()


@pytest.mark.serial
def test_realtime_ignores_reordered_controls_and_measures_round_trip(server):
    srv = server(realtime=True, rate_hz=200.0)
    p = Peer(srv.local_address)
    p.hello()
    for _ in range(40):
        s = p.recv_sensor()
        p.answer(s.time_usec, 0.9)
    p.answer(s.time_usec - 5000, 0.0)  # a reordered, older answer: must not win
    p.recv_sensor()
    c = srv.counters
    assert c.stale_controls == 1
    assert c.round_trip.count >= 35
    assert 0.0 < c.round_trip.percentile(50) < 5000.0  # us: well inside a 5 ms period
    assert srv.last_actuators is not None and srv.last_actuators.inputs[0] == pytest.approx(
        8.1, rel=1e-6
    )
    p.close()


def test_a_stray_heartbeat_does_not_take_the_link(server):
    """Another local process sending valid frames to the plant port (a HEARTBEAT, even
    HIL_ACTUATOR_CONTROLS for the current step) gets nothing and drives nothing."""
    srv = server(lockstep_timeout_s=0.5)
    a = Peer(srv.local_address)
    a.hello()
    stranger = Peer(srv.local_address)
    stranger.sock.settimeout(0.2)
    for _ in range(20):
        s = a.recv_sensor()
        stranger.hello()
        stranger.answer(s.time_usec, 1.0)  # a forged full-thrust answer for this very step
        a.answer(s.time_usec, 0.0)
    with pytest.raises(TimeoutError):
        stranger.recv_sensor()
    c = srv.counters
    assert c.peer_changes == 0 and c.resends == 0 and c.foreign_datagrams >= 20
    assert srv.state.position_m[2] == 0.0  # zero thrust on the ground: the forgery did nothing
    a.close()
    stranger.close()
