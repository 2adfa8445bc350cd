"""The plant's TCP server link in-process (what PX4 SITL connects to), against a socket peer
that behaves as PX4 does: a stream (frames split across writes), silent while it boots,
per-motor commands (quad_x), and a peer that disconnects mid-flight and a new one after it.
"""

from __future__ import annotations

import math
import socket
import threading
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from simplant import hil
from simplant.plant import Plant

pytestmark = pytest.mark.timeout(60)

HOVER_SCENARIO = """
name = "hover-test"
[initial]
position_m = [0.0, 0.0, 0.0]
[ground]
enabled = true
"""
HOVER_U = 0.8 * 9.81 / 9.0  # per-motor command that holds the weight (quad_x, 2.25 N each)


class StreamPeer:
    """A TCP client speaking MAVLink 2 as PX4's simulator_mavlink does."""

    def __init__(self, addr) -> None:
        self.sock = socket.create_connection(addr, timeout=5.0)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.mav = mavlink.MAVLink(None, 1, 1)
        self.rx = mavlink.MAVLink(None)
        self.pending: list = []

    def recv_sensor(self, timeout_s: float = 5.0):
        end = time.monotonic() + timeout_s
        while True:
            while self.pending:
                m = self.pending.pop(0)
                if m.get_type() == "HIL_SENSOR":
                    return m
            self.sock.settimeout(max(0.01, end - time.monotonic()))
            data = self.sock.recv(65536)
            if not data:
                raise ConnectionError("plant closed the link")
            self.pending += self.rx.parse_buffer(data) or []

    def frame(self, t: int, controls, mode: int = 129) -> bytes:
        c = [*controls, *[0.0] * (16 - len(controls))]
        return self.mav.hil_actuator_controls_encode(t, c, mode, 1).pack(self.mav)

    def answer(self, t: int, controls=(HOVER_U,) * 4, split: bool = False, mode: int = 129):
        buf = self.frame(t, controls, mode)
        if not split:
            self.sock.sendall(buf)
            return
        self.sock.sendall(buf[:7])  # the header cut in two: the rest comes in a later read
        time.sleep(0.02)
        self.sock.sendall(buf[7:])

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def tcp_server(tmp_path):
    f = tmp_path / "hover.toml"
    f.write_text(HOVER_SCENARIO)
    made: list[tuple[hil.HilServer, threading.Thread]] = []

    def _make(**cfg) -> hil.HilServer:
        plant = Plant.from_files(vehicle="quad_x", scenario=f, ideal=True)
        cfg = {"rate_hz": 250.0, "time_origin_us": 1_000_000, **cfg}
        srv = hil.HilServer(plant, hil.HilConfig(link="tcpin:127.0.0.1:0", **cfg)).open()
        th = threading.Thread(target=srv.run, daemon=True)
        th.start()
        made.append((srv, th))
        return srv

    yield _make
    for srv, th in made:
        srv.stop()
        th.join(5)
        assert not th.is_alive(), "HilServer.run did not return after stop()"
        srv.close()


def wait_for(pred, timeout_s: float = 5.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return
        time.sleep(0.005)
    raise AssertionError("condition not met")


def test_frames_split_across_reads_parse_and_lockstep_holds(tcp_server):
    srv = tcp_server()
    p = StreamPeer(srv.local_address)
    try:
        for i in range(20):
            s = p.recv_sensor()
            assert s.time_usec == 1_000_000 + i * 4000  # time origin, 250 Hz
            p.answer(s.time_usec, split=(i % 3 == 0))
        p.recv_sensor()
        c = srv.counters
        assert c.steps == 20 and c.controls == 20
        assert c.malformed == 0 and c.resends == 0 and c.stale_controls == 0
    finally:
        p.close()


def test_freerun_until_the_first_answer_then_lockstep(tcp_server):
    """PX4 answers nothing while it boots: the plant keeps stepping, one step per period of
    wall time, with zero inputs; from the first answer on it waits for every answer."""
    srv = tcp_server(freerun_until_answer=True)
    p = StreamPeer(srv.local_address)
    try:
        wait_for(lambda: srv.counters.freerun_steps >= 10)
        s = p.recv_sensor()  # an old one (the first queued): answering it ends the boot
        p.answer(s.time_usec)
        steps_then = srv.counters.steps
        # the plant now waits for the answer to the step it sent last: nothing moves
        time.sleep(0.2)
        assert srv.counters.steps <= steps_then + 1
        backlog = srv.counters.freerun_steps
        for _ in range(backlog + 20):  # answer the queued old steps, then 20 in lockstep
            last = p.recv_sensor()
            p.answer(last.time_usec)
        wait_for(lambda: srv.last_actuators.time_usec == last.time_usec)
        c = srv.counters
        assert c.freerun_steps <= backlog + 1  # no more free-running once it answered
        assert c.resends == 0 and c.stale_controls >= backlog - 2  # the old answers dropped
        assert c.steps == c.freerun_steps + c.controls
    finally:
        p.close()


def test_disconnect_mid_flight_waits_for_the_next_client_and_resumes(tcp_server):
    srv = tcp_server(lockstep_timeout_s=0.05)
    a = StreamPeer(srv.local_address)
    for _ in range(25):
        s = a.recv_sensor()
        a.answer(s.time_usec)
    s = a.recv_sensor()  # step 25 sent; A stays silent, then goes away
    wait_for(lambda: srv.counters.answer_waits >= 2)  # the stream is reliable: it waits...
    assert srv.counters.resends == 0  # ...and never re-sends (PX4 would not answer a repeat)
    a.close()
    wait_for(lambda: srv.counters.disconnects == 1)
    time.sleep(0.2)
    assert srv.counters.steps == 25  # waiting, not stepping, not crashing
    b = StreamPeer(srv.local_address)
    try:
        s2 = b.recv_sensor()
        assert s2.time_usec == s.time_usec  # step 25 again, to the newcomer
        for _ in range(10):
            b.answer(s2.time_usec)
            s2 = b.recv_sensor()
        c = srv.counters
        assert c.steps == 35 and c.peer_changes == 1 and c.resends == 0
    finally:
        b.close()


def test_bad_motor_commands_are_rejected_counted_and_never_fly(tcp_server):
    srv = tcp_server()
    p = StreamPeer(srv.local_address)
    try:
        s = p.recv_sensor()
        p.answer(s.time_usec, (math.nan, 0.5, 0.5, 0.5))
        s = p.recv_sensor()
        p.answer(s.time_usec, (2.0, 0.5, 0.5, 0.5))
        s = p.recv_sensor()
        p.answer(s.time_usec, (1.0, 1.0, 1.0, 1.0), mode=1)  # full throttle, disarmed
        p.recv_sensor()
        c = srv.counters
        assert c.rejected_motor_commands == 2 and c.nonfinite_controls == 1
        assert c.steps == 3
        assert srv.state.position_m[2] == 0.0  # still on the ground: nothing was applied
    finally:
        p.close()


def test_a_peer_that_never_connects_leaves_the_plant_waiting_and_stoppable(tcp_server):
    srv = tcp_server(freerun_until_answer=True)
    time.sleep(0.3)
    assert srv.counters.steps == 0 and srv.transport.peer is None
    t0 = time.monotonic()
    srv.stop()
    wait_for(lambda: srv.counters.stepping_wall_s == 0.0 and srv._stop)
    assert time.monotonic() - t0 < 2.0
