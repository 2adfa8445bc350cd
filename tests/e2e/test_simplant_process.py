"""The real `simplant` process against a pymavlink peer in the test (lockstep and real time).

Every process is started on a free loopback port and stopped by the test; every wait has a
timeout. Tolerances come from the physics: hover at u1 = m g on the ideal model is exact up
to the float32 quantisation of controls[0] (a relative 6e-8 of g, i.e. micrometres in 2 s),
while a wrong thrust mapping would move the vehicle metres.
"""

from __future__ import annotations

import json
import math
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from quadsil import supervise, wire
from quadsil.frames import GeoOrigin, quat_ned_frd_from_internal
from tests.conftest import free_udp_port

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(60)]

REPO = Path(__file__).resolve().parents[2]
G = 9.81  # the vehicle file's g
MASS = 0.8
HOVER_CONTROL = MASS * G / wire.THRUST_MAX_N
ARMED = wire.MAV_MODE_FLAG_SAFETY_ARMED
LOCKSTEP = wire.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
HOME = GeoOrigin(47.397742, 8.545594, 488.0)

GROUND_SCENARIO = """
name = "ground-test"
[initial]
position_m = [0.0, 0.0, 0.0]
euler_deg = [0.0, 0.0, 30.0]
[ground]
enabled = true
[uncertainty]
enabled = false
[disturbance]
model = "off"
"""

AIR_SCENARIO = """
name = "air-test"
[initial]
position_m = [3.0, -2.0, 10.0]
[ground]
enabled = false
"""


# ---------------------------------------------------------------------------------------
# harness
# ---------------------------------------------------------------------------------------
class Proc:
    """A `python -m simplant` subprocess; stdout lines collected by a reader thread."""

    def __init__(self, port: int, *args: str) -> None:
        env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
        pace = [] if "--realtime" in args else ["--speed-factor", "max"]  # the suite: unpaced
        self.proc = supervise.spawn(
            [sys.executable, "-m", "simplant", "--link", f"udpin:127.0.0.1:{port}", *args, *pace],
            cwd=REPO,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.lines: queue.Queue[str] = queue.Queue()
        self.stdout: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.stdout.append(line)
            self.lines.put(line)

    def wait_status(self, timeout_s: float = 20.0) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.1)
            except queue.Empty:
                if self.proc.poll() is not None:
                    raise AssertionError(f"simplant exited: {self.proc.stderr.read()}") from None
                continue
            if line.startswith("simplant: link"):
                return line
        raise AssertionError("no status line from simplant")

    def stop(self, timeout_s: float = 10.0) -> dict:
        """SIGTERM, wait, return the stats JSON (asserts a clean exit 0)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)
            raise AssertionError("simplant did not stop on SIGTERM") from None
        return self.stats()

    def stats(self) -> dict:
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            for line in self.stdout:
                if line.startswith("simplant: stats "):
                    assert self.proc.wait(5) == 0
                    return json.loads(line[len("simplant: stats ") :])
            time.sleep(0.02)
        raise AssertionError(f"no stats line: {self.stdout}")

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(5)


class Peer:
    """A trivial autopilot: HEARTBEAT first, then answers HIL_SENSOR steps."""

    def __init__(self, port: int) -> None:
        self.addr = ("127.0.0.1", port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(5.0)
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.rx = mavlink.MAVLink(None)
        self.rx.robust_parsing = True
        self.raw: list[bytes] = []  # datagrams of the last step
        self.answered_usec = -1

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)
        self.mav.seq = (self.mav.seq + 1) & 0xFF

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)

    def hello(self) -> None:
        self.send(self.mav.heartbeat_encode(2, 12, 0, 0, 0))

    def recv_step(self, timeout_s: float = 5.0) -> list:
        """The messages of one step, in order, ending with HIL_SENSOR: one datagram a step."""
        self.sock.settimeout(timeout_s)
        data, _ = self.sock.recvfrom(65535)
        self.raw = [data]
        msgs = self.rx.parse_buffer(data) or []
        assert msgs, "a datagram without a MAVLink frame"
        assert msgs[-1].get_type() == "HIL_SENSOR", "HIL_SENSOR ends each step's datagram"
        assert all(m.get_type() != "HIL_SENSOR" for m in msgs[:-1])
        return msgs

    def answer(self, time_usec: int, c0: float = 0.0, mode: int = ARMED, moments=(0, 0, 0)):
        controls = [c0, *moments] + [0.0] * 12
        self.send(self.mav.hil_actuator_controls_encode(time_usec, controls, mode, LOCKSTEP))

    def run(self, n: int, c0: float, mode: int = ARMED) -> list:
        """n lockstep exchanges (re-sent duplicates skipped); the messages of the last."""
        msgs: list = []
        done = 0
        while done < n:
            msgs = self.recv_step()
            t = msgs[-1].time_usec
            if t <= self.answered_usec:
                continue  # a re-send of a step already answered
            self.answer(t, c0, mode)
            self.answered_usec = t
            done += 1
        return msgs

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def start(tmp_path):
    started: list[tuple[Proc, Peer]] = []

    def _start(*args: str, scenario: str | None = None) -> tuple[Proc, Peer]:
        port = free_udp_port()
        extra = list(args)
        if scenario is not None:
            f = tmp_path / f"scenario{len(started)}.toml"
            f.write_text(scenario)
            extra += ["--scenario", str(f)]
        plant = Proc(port, *extra)
        peer = Peer(port)
        started.append((plant, peer))
        plant.wait_status()
        peer.hello()
        return plant, peer

    yield _start
    for plant, peer in started:
        plant.kill()
        peer.close()


def by_type(msgs: list) -> dict:
    return {m.get_type(): m for m in msgs}


# ---------------------------------------------------------------------------------------
# tests
# ---------------------------------------------------------------------------------------
def test_first_step_every_field_at_rest_on_the_ground(start):
    plant, peer = start("--ideal", scenario=GROUND_SCENARIO)
    msgs = peer.recv_step()
    types = [m.get_type() for m in msgs]
    assert types == ["HIL_GPS", "HIL_STATE_QUATERNION", "ODOMETRY", "HIL_SENSOR"]
    m = by_type(msgs)
    assert all(x.time_usec == 0 for x in msgs)
    assert all(x.get_srcSystem() == 1 for x in msgs)

    s = m["HIL_SENSOR"]
    # at rest: specific force = +g up = -g along FRD z; no rotation
    assert (s.xacc, s.yacc) == pytest.approx((0.0, 0.0), abs=1e-6)
    assert s.zacc == pytest.approx(-G, abs=1e-5)
    assert (s.xgyro, s.ygyro, s.zgyro) == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    # psi = 30 deg ENU = nose 60 deg east of north: body FRD field = Rz(60 deg)^T field_NED
    bn, be, bd = 0.21, 0.015, 0.43
    yaw = math.radians(60.0)
    mx = math.cos(yaw) * bn + math.sin(yaw) * be
    my = -math.sin(yaw) * bn + math.cos(yaw) * be
    assert (s.xmag, s.ymag, s.zmag) == pytest.approx((mx, my, bd), abs=1e-6)
    p_home = 1013.25 * (1.0 - 0.0065 * 488.0 / 288.15) ** 5.255876
    assert s.abs_pressure == pytest.approx(p_home, abs=1e-3)  # hPa
    assert s.pressure_alt == pytest.approx(488.0, abs=0.05)  # m AMSL (float32 of hPa)
    assert s.temperature == pytest.approx(15.0 - 0.0065 * 488.0, abs=1e-4)  # deg C
    assert s.diff_pressure == 0.0
    need = wire.HIL_SENSOR_ACCEL | wire.HIL_SENSOR_GYRO | wire.HIL_SENSOR_MAG
    need |= wire.HIL_SENSOR_BARO | wire.HIL_SENSOR_RESET
    assert s.fields_updated & need == need

    gps = m["HIL_GPS"]
    assert gps.fix_type == 3
    assert gps.lat == round(HOME.lat_deg * 1e7) and gps.lon == round(HOME.lon_deg * 1e7)
    assert gps.alt == 488_000  # mm AMSL
    assert (gps.vn, gps.ve, gps.vd, gps.vel) == (0, 0, 0, 0)
    assert gps.cog == 65535  # unknown at zero ground speed
    assert gps.eph == 30 and gps.epv == 50 and gps.satellites_visible == 10  # defaults, cm

    q_expect = quat_ned_frd_from_internal((0.0, 0.0, math.radians(30.0)))
    hsq = m["HIL_STATE_QUATERNION"]
    assert hsq.attitude_quaternion == pytest.approx(q_expect, abs=1e-7)
    assert (hsq.lat, hsq.lon, hsq.alt) == (gps.lat, gps.lon, 488_000)
    assert (hsq.vx, hsq.vy, hsq.vz) == (0, 0, 0)
    assert (hsq.xacc, hsq.yacc) == (0, 0)
    assert hsq.zacc == round(-G / 9.80665 * 1000.0)  # mG, body FRD specific force

    od = m["ODOMETRY"]
    assert od.frame_id == mavlink.MAV_FRAME_LOCAL_NED
    assert od.child_frame_id == mavlink.MAV_FRAME_BODY_FRD
    assert (od.x, od.y, od.z) == (0.0, 0.0, 0.0)
    assert od.q == pytest.approx(q_expect, abs=1e-7)
    assert math.isnan(od.pose_covariance[0]) and math.isnan(od.velocity_covariance[0])
    assert od.estimator_type == mavlink.MAV_ESTIMATOR_TYPE_MOCAP

    peer.answer(0, 0.0, mode=0)
    second = peer.recv_step()
    assert all(x.time_usec == 2000 for x in second)  # 500 Hz: t_1 = 2 ms
    assert second[0].get_type() == "HIL_STATE_QUATERNION"  # GPS only every 100 ms
    assert not second[-1].fields_updated & wire.HIL_SENSOR_RESET  # reset bit only once
    plant.stop()


def test_disarmed_is_zero_thrust_armed_lifts_off(start):
    plant, peer = start("--ideal", scenario=GROUND_SCENARIO)
    last = peer.run(100, c0=1.0, mode=0)  # full thrust, but disarmed
    od = by_type(last)["ODOMETRY"]
    assert (od.x, od.y, od.z, od.vz) == (0.0, 0.0, 0.0, 0.0)
    # armed, full thrust 9 N on 0.8 kg: a = 9/0.8 - 9.81 = 1.44 m/s^2 up
    peer.run(249, c0=1.0, mode=ARMED)
    od = by_type(peer.recv_step())["ODOMETRY"]  # step 349: the plant has stepped 349 times
    t = 249 * 0.002  # the thrust acted over 249 steps when step 350 is sampled
    a = wire.THRUST_MAX_N / MASS - G
    assert -od.z == pytest.approx(0.5 * a * t * t, rel=0.02)
    assert -od.vz == pytest.approx(a * t, rel=0.02)  # body FRD z = -up at zero attitude
    stats = plant.stop()
    assert stats["steps"] == 349 and stats["resends"] == 0 and stats["stale_controls"] == 0


def test_armed_hover_thrust_holds_position_in_the_air(start):
    plant, peer = start("--ideal", scenario=AIR_SCENARIO)
    first = by_type(peer.recv_step())
    peer.answer(0, HOVER_CONTROL)
    peer.run(999, HOVER_CONTROL)
    last = by_type(peer.recv_step())  # step 1000: 2 s of hover thrust
    od0, od = first["ODOMETRY"], last["ODOMETRY"]
    assert (od0.x, od0.y, od0.z) == pytest.approx((-2.0, 3.0, -10.0), abs=1e-6)  # NED of ENU
    assert (od.x, od.y, od.z) == pytest.approx((-2.0, 3.0, -10.0), abs=1e-4)
    assert last["HIL_SENSOR"].zacc == pytest.approx(-G, abs=1e-4)
    assert last["HIL_SENSOR"].time_usec == 1000 * 2000
    assert plant.stop()["steps"] == 1000


def test_moment_mapping_and_sign_on_the_wire(start):
    """controls[3] = +1 is a positive body-FRD z moment (yaw right): NED yaw rate > 0."""
    plant, peer = start("--ideal", scenario=AIR_SCENARIO)
    for _ in range(50):
        msgs = peer.recv_step()
        peer.answer(msgs[-1].time_usec, HOVER_CONTROL, moments=(0.0, 0.0, 0.05))
    s = by_type(peer.recv_step())["HIL_SENSOR"]
    # paper model, ideal: r_dot = u4 / Jz = 0.4 / 0.01567 rad/s^2 over 50 steps of 2 ms
    assert s.zgyro == pytest.approx(0.4 / 0.01567 * 0.1, rel=1e-3)
    assert s.xgyro == pytest.approx(0.0, abs=1e-9)
    plant.stop()


def test_lockstep_timeout_resends_the_same_step_and_never_steps_alone(start):
    plant, peer = start("--ideal", "--lockstep-timeout", "0.15", scenario=GROUND_SCENARIO)
    peer.recv_step()
    first_raw = list(peer.raw)
    t0 = time.monotonic()
    for _ in range(3):  # stay silent: the same datagrams come again, every 0.15 s
        peer.recv_step(timeout_s=2.0)
        assert peer.raw == first_raw  # byte for byte (same sequence numbers too)
    assert time.monotonic() - t0 == pytest.approx(0.45, abs=0.2)
    peer.answer(0, 0.0)
    nxt = peer.recv_step()
    assert nxt[-1].time_usec == 2000
    stats = plant.stop()
    assert stats["resends"] >= 3 and stats["steps"] == 1


def test_bad_bytes_and_stale_controls_are_counted_and_ignored(start):
    plant, peer = start("--ideal", scenario=GROUND_SCENARIO)
    msgs = peer.run(5, 0.0)
    t = msgs[-1].time_usec + 2000
    peer.recv_step()
    good = peer.mav.hil_actuator_controls_encode(t, [1.0] + [0.0] * 15, ARMED, LOCKSTEP)
    frame = bytearray(good.pack(peer.mav))
    bad_crc = bytes(frame[:-1] + bytes([frame[-1] ^ 0xFF]))
    junk = [
        bytes(range(7, 120)),  # no MAVLink start byte
        bytes(frame[:14]),  # truncated frame
        bad_crc,  # right time_usec, bad checksum: must not be taken
        b"\xfd\xff\x00\x00\x00\x01\x01\xee\xee\xee" + b"\x00" * 10,  # lies about its length
    ]
    for j in junk:
        peer.send_raw(j)
    peer.answer(t - 2000, 1.0)  # an old step's answer: stale
    # the plant must still be waiting for step t: nothing new arrives
    peer.sock.settimeout(0.2)
    with pytest.raises(TimeoutError):
        peer.sock.recvfrom(65535)
    peer.answer(t, 0.0)
    nxt = peer.recv_step()
    assert nxt[-1].time_usec == t + 2000
    od = by_type(nxt)["ODOMETRY"]
    assert od.z == 0.0  # the full-thrust frames were not applied
    stats = plant.stop()
    assert stats["malformed"] == len(junk)
    assert stats["stale_controls"] == 1
    assert stats["steps"] == 6


def test_nonfinite_controls_count_and_read_as_zero(start):
    plant, peer = start("--ideal", scenario=AIR_SCENARIO)
    msgs = peer.recv_step()
    peer.answer(msgs[-1].time_usec, float("nan"), moments=(float("inf"), 0.0, 0.0))
    s = by_type(peer.recv_step())
    # zero thrust for one 2 ms step: free fall, vz = g dt down; no roll rate from the inf
    assert s["ODOMETRY"].vz == pytest.approx(G * 0.002, rel=1e-6)
    assert s["HIL_SENSOR"].xgyro == 0.0
    stats = plant.stop()
    assert stats["nonfinite_controls"] == 1


def test_duration_ends_the_run_and_log_is_flushed(start, tmp_path):
    log = tmp_path / "run.csv"
    plant, peer = start("--ideal", "--duration", "1.0", "--log", str(log), scenario=AIR_SCENARIO)
    peer.run(300, HOVER_CONTROL)
    time.sleep(1.3)  # the plant waits for step 300; the log must be on disk by now
    rows = log.read_text().splitlines()
    assert rows[0].startswith("t_s,x_m,y_m,z_m")
    assert len(rows) >= 300  # header + at least 299 steps
    peer.run(200, HOVER_CONTROL)
    stats = plant.stats()  # exits by itself after 500 steps = 1.0 s
    assert stats["steps"] == 500
    rows = log.read_text().splitlines()
    assert len(rows) == 501
    last = dict(zip(rows[0].split(","), rows[-1].split(","), strict=True))
    assert float(last["t_s"]) == pytest.approx(0.998)
    assert float(last["u1_cmd"]) == pytest.approx(MASS * G, rel=1e-6)
    assert float(last["z_m"]) == pytest.approx(10.0, abs=1e-4)


@pytest.mark.serial
def test_realtime_steps_on_the_wall_clock(start):
    plant, peer = start("--ideal", "--realtime", "--duration", "1.0", scenario=AIR_SCENARIO)
    t0 = time.monotonic()
    n = 0
    try:
        while True:
            msgs = peer.recv_step(timeout_s=1.0)
            peer.answer(msgs[-1].time_usec, HOVER_CONTROL)
            n += 1
    except TimeoutError:
        pass
    wall = time.monotonic() - t0 - 1.0  # minus the final recv timeout
    stats = plant.stats()
    assert stats["steps"] == 500
    # Real time, not as fast as possible (500 lockstep steps take ~0.1 s): the plant's own
    # stepping clock holds 1 s; the test's clock only bounds it from below (a busy machine
    # may start the test's clock early, never late).
    assert stats["stepping_wall_s"] == pytest.approx(1.0, abs=0.15)
    assert wall >= 0.85
    assert n >= 490
    assert stats["round_trip_us"]["count"] >= 490
    # generous (other processes share the 2 cores): catches an order-of-magnitude
    # regression, not scheduler noise
    assert stats["step_lag_us"]["p50"] < 2000.0  # half the steps on time within a period
    assert stats["late_steps"] < 250


@pytest.mark.serial
def test_realtime_silent_peer_means_zero_inputs(start):
    plant, peer = start("--ideal", "--realtime", "--duration", "1.0", scenario=AIR_SCENARIO)
    msgs = peer.recv_step()
    peer.answer(msgs[-1].time_usec, HOVER_CONTROL)
    stats = plant.stats()  # never answered again: after 0.5 s the plant drops to zero
    assert stats["steps"] == 500
    # step k is never taken before t0 + k dt, so every step after ~0.5 s is zero-input;
    # a loaded machine can only add late steps to that, never remove any
    assert 240 <= stats["zero_input_steps"] <= 499


def test_bad_scenario_exits_nonzero_with_file_key_problem(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[initial]\nposition_m = [0.0, 0.0]\n[ground]\nenabled = "yes"\n')
    port = free_udp_port()
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "simplant",
            "--link",
            f"udpin:127.0.0.1:{port}",
            "--scenario",
            str(bad),
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert r.returncode == 2
    assert str(bad) in r.stderr
    assert "initial.position_m" in r.stderr or "ground.enabled" in r.stderr
    assert "expected" in r.stderr


def test_sigterm_while_waiting_for_the_peer_exits_cleanly():
    port = free_udp_port()
    plant = Proc(port, "--ideal")
    try:
        plant.wait_status()
        t0 = time.monotonic()
        stats = plant.stop()
        assert time.monotonic() - t0 < 2.0
        assert stats["steps"] == 0
    finally:
        plant.kill()


def test_fuzzed_datagrams_from_another_port_neither_crash_nor_redirect(start):
    """5,000 random and mutated datagrams from a second socket while the exchange goes on:
    the process keeps stepping, keeps streaming to the real peer, and counts the junk."""
    import random

    plant, peer = start("--ideal", scenario=AIR_SCENARIO)
    rng = random.Random(7)
    hb = bytes(peer.mav.heartbeat_encode(2, 12, 0, 0, 0).pack(peer.mav))
    ctrl = bytes(
        peer.mav.hil_actuator_controls_encode(0, [1.0] + [0.0] * 15, ARMED, LOCKSTEP).pack(peer.mav)
    )
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent = 0
    try:
        for _ in range(50):
            msgs = peer.recv_step()
            for _ in range(100):
                if rng.random() < 0.5:
                    data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 280)))
                else:
                    b = bytearray(rng.choice((hb, ctrl)))
                    for _ in range(rng.randrange(1, 4)):
                        b[rng.randrange(1, len(b))] = rng.randrange(256)  # keep the start byte
                    data = bytes(b[: rng.randrange(2, len(b) + 1)])
                junk.sendto(data, peer.addr)
                sent += 1
            peer.answer(msgs[-1].time_usec, HOVER_CONTROL)
        last = by_type(peer.recv_step())
    finally:
        junk.close()
    assert last["HIL_SENSOR"].time_usec == 50 * 2000  # the real peer still gets every step
    assert last["ODOMETRY"].z == pytest.approx(-10.0, abs=1e-4)  # no junk thrust applied
    stats = plant.stop()
    assert stats["steps"] == 50
    assert stats["peer_changes"] == 0
    assert stats["malformed"] >= 0.95 * sent


def test_a_flood_neither_starves_resends_nor_blocks_sigterm(start):
    plant, peer = start("--ideal", "--lockstep-timeout", "0.1", scenario=AIR_SCENARIO)
    peer.recv_step()
    stop = threading.Event()

    def flood() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            junk = bytes(range(1, 200))
            deadline = time.monotonic() + 10.0
            while not stop.is_set() and time.monotonic() < deadline:
                for _ in range(50):
                    s.sendto(junk, peer.addr)

    th = threading.Thread(target=flood, daemon=True)
    th.start()
    try:
        time.sleep(0.3)
        again = peer.recv_step(timeout_s=2.0)  # re-sends still come through the flood
        assert again[-1].time_usec == 0
        t0 = time.monotonic()
        plant.proc.send_signal(signal.SIGTERM)
        plant.proc.wait(3.0)
        assert time.monotonic() - t0 < 2.0
    finally:
        stop.set()
        th.join(5)
    stats = plant.stats()
    assert stats["resends"] >= 1 and stats["malformed"] > 100 and stats["steps"] == 0
