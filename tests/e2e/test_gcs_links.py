"""The autopilot's ground-station link over byte streams (issue 16, item 6, the GCS side).

- Serial at 57600 baud, a telemetry radio's rate: two pseudo-terminals joined by a relay that
  carries at most what a 57600-baud line does, 5 760 B/s each way (tests/support/ptypair.py;
  a pty alone has no baud rate). A pymavlink ground station on one end, the autopilot of a
  lockstep stack (simplant over UDP) on the other: HEARTBEAT, every parameter, arm, take off,
  and over the whole ~10 s not one frame lost (the sequence numbers of the autopilot's frames
  run without a gap, nothing malformed) nor dropped by the autopilot (its link counters);
  a RADIO_STATUS saying the radio's buffer is nearly full slows the streams down.
  The autopilot's network streams need up to 7.4 kB/s, more than the line: without the
  stream budget (autopilot/mavlink/budget.py; `--gcs-rate-bytes 0`) they fill it and the
  parameter list does not get through (19 of 153 in 20 s, measured). Then `gs --link
  serial:/dev/pts/N:57600` takes the port over and lands the vehicle.
- TCP server (`--gcs tcpin:`): two clients at once both get the streams, a command sent one
  byte per write is answered (to its sender only), and `gs --link tcp:...` reads the vehicle.
- TCP client (`--gcs tcp:`): the autopilot connects to a listening `gs --link tcpin:...`.
"""

from __future__ import annotations

import json
import math
import os
import socket
import time

import pytest

from tests.conftest import free_tcp_port, free_udp_port
from tests.support.procs import Proc, running, wait_for
from tests.support.ptypair import PtyPair

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(120)]

BAUD = 57600
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_REQUEST_MESSAGE = 512
MAVLINK_MSG_ID_AUTOPILOT_VERSION = 148
LANDED_IN_AIR = 2


class SeqWatch:
    """Every frame the autopilot (system 1, component 1) sent, by sequence number: a gap is a
    lost frame. Counting starts at the first good frame (opening a port flushes its input,
    and may cut the frame that was arriving)."""

    def __init__(self) -> None:
        self.last: int | None = None
        self.frames = 0
        self.lost = 0
        self.bad = 0

    def __call__(self, _conn, msg) -> None:
        if msg.get_type() == "BAD_DATA":
            self.bad += self.last is not None
            return
        if (msg.get_srcSystem(), msg.get_srcComponent()) != (1, 1):
            return
        seq = msg.get_seq()
        if self.last is not None:
            self.lost += (seq - self.last - 1) % 256
        self.last = seq
        self.frames += 1


def _stack(gcs_url: str, plant_port: int, extra: list[str] | None = None):
    plant = Proc(
        ["simplant", "--link", f"udpin:127.0.0.1:{plant_port}", "--scenario", "hover",
         "--seed", "5"],
        "simplant",
    )  # fmt: skip
    ap = Proc(
        ["autopilot", "--plant", f"udpout:127.0.0.1:{plant_port}", "--gcs", gcs_url,
         "--api", "none", "--no-zenoh", *(extra or [])],
        "autopilot",
    )  # fmt: skip
    return plant, ap


def _command(conn, cmd: int, *params: float, timeout: float = 5.0):
    p = [*params, *[0.0] * (7 - len(params))]
    conn.mav.command_long_send(1, 1, cmd, 0, *p)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=end - time.monotonic())
        if m is not None and m.command == cmd:
            return m
    raise TimeoutError(f"no COMMAND_ACK for command {cmd}")


def _link_stats(ap: Proc, name: str = "gcs") -> dict:
    prefix = f"autopilot: {name} link {{"
    line = next(x for x in ap.lines if x.startswith(prefix))
    return json.loads(line[len(prefix) - 1 :])


def test_a_57600_baud_serial_link_carries_everything_without_loss(tmp_path) -> None:
    pair = PtyPair(baud=BAUD)
    plant, ap = _stack(f"serial:{pair.a_name}:{BAUD}", free_udp_port())
    watch = SeqWatch()
    try:
        with running(plant, ap):
            conn = mavutil.mavlink_connection(
                pair.b_name, baud=BAUD, source_system=255, source_component=190
            )
            conn.mav.robust_parsing = True
            conn.message_hooks.append(watch)
            try:
                t0 = time.monotonic()
                _fly(conn, ap)
                # ~10 s of the link in all, the last seconds flying
                while time.monotonic() - t0 < 10.0:
                    conn.recv_match(blocking=True, timeout=0.5)
                    _heartbeat(conn)
                wall = time.monotonic() - t0
                attitudes = _after_a_congested_radio(conn)
            finally:
                conn.close()
            # gs over the same port (the test's ground station has let it go): it lands
            gs = Proc(
                ["groundstation", "--link", f"serial:{pair.b_name}:{BAUD}", "--timeout", "20",
                 "land", "--wait"],
                "gs",
            )  # fmt: skip
            wait_for(lambda: not gs.alive(), 60, "gs land --wait")
            assert gs.p.returncode == 0, gs.output + ap.output
            assert "landed and disarmed" in gs.output, gs.output
        stats = _link_stats(ap)
    finally:
        pair.close()
    rate = pair.a_to_b / (time.monotonic() - t0)
    print(f"57600 baud: {watch.frames} frames in {wall:.1f} s, lost {watch.lost}, "
          f"autopilot sent {stats['sent_bytes']} B (line average {rate:.0f} B/s of 5760), "
          f"dropped {stats['dropped_frames']}; ATTITUDE in 3 s after RADIO_STATUS "
          f"{attitudes}")  # fmt: skip
    assert watch.frames > 300, watch.frames  # streams at radio rates, ~40 frames/s
    assert watch.lost == 0 and watch.bad == 0, vars(watch)
    assert stats["dropped_frames"] == 0 and stats["bad_packets"] == 0, stats
    # 15 Hz would be ~45 in 3 s; 0.8^6 of it ~12 (a loaded machine sends fewer, never more)
    assert attitudes <= 25, f"{attitudes} ATTITUDE in 3 s after RADIO_STATUS txbuf 5 %"


def _after_a_congested_radio(conn) -> int:
    """A radio says its buffer is nearly full (txbuf 5 %, six times: PX4 scales by 0.8 each):
    how many ATTITUDE come in the next 3 s."""
    for _ in range(6):
        conn.mav.radio_status_send(200, 200, 5, 20, 20, 0, 0)
    n, end = 0, time.monotonic() + 3.0
    while time.monotonic() < end:
        m = conn.recv_match(type="ATTITUDE", blocking=True, timeout=0.5)
        n += m is not None
    return n


def _heartbeat(conn, state={"next": 0.0}) -> None:  # noqa: B006 - one clock per test run
    if time.monotonic() >= state["next"]:
        conn.mav.heartbeat_send(6, 8, 0, 0, 4)  # a GCS: the autopilot's link-loss check
        state["next"] = time.monotonic() + 1.0


def _fly(conn, ap: Proc) -> None:
    hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=30)
    assert hb is not None, "no HEARTBEAT over the serial link\n" + ap.output
    _heartbeat(conn)
    # every parameter, in the line's time (153 x 37 B: ~2 s beside the streams)
    conn.mav.param_request_list_send(1, 1)
    seen: dict[int, str] = {}
    total = None
    end = time.monotonic() + 20
    while (total is None or len(seen) < total) and time.monotonic() < end:
        m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
        _heartbeat(conn)
        if m is not None:
            total = m.param_count
            seen[m.param_index] = m.param_id
    assert total and len(seen) == total, f"{len(seen)} of {total} parameters"

    def armed() -> bool:
        _heartbeat(conn)
        return _command(conn, MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0

    wait_for(armed, 60, "arming accepted", poll=0.2)  # the estimator converges first
    nan = math.nan
    assert _command(conn, MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan).result == 0

    def in_air() -> bool:
        _heartbeat(conn)
        m = conn.recv_match(type="EXTENDED_SYS_STATE", blocking=True, timeout=1.0)
        return m is not None and m.landed_state == LANDED_IN_AIR

    wait_for(in_air, 30, "in the air", poll=0.0)


class TcpClient:
    """A raw TCP ground station: frames parsed from whatever the reads return."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=5)
        self.sock.settimeout(0.2)
        self.mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.got: list = []

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            if not data:
                return
            self.got += [m for m in self.mav.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]

    def types(self) -> set[str]:
        return {m.get_type() for m in self.got}

    def close(self) -> None:
        self.sock.close()


def test_tcpin_serves_two_clients_and_parses_frames_split_across_reads() -> None:
    port = free_tcp_port()
    plant, ap = _stack(f"tcpin:127.0.0.1:{port}", free_udp_port())
    with running(plant, ap):
        a = wait_for(lambda: _try_connect(port), 30, "the autopilot's TCP server")
        b = TcpClient(port)
        try:
            # one COMMAND_LONG (REQUEST_MESSAGE AUTOPILOT_VERSION) from a, a byte per write
            frame = a.mav.heartbeat_encode(6, 8, 0, 0, 4).pack(a.mav)
            frame += a.mav.command_long_encode(
                1, 1, MAV_CMD_REQUEST_MESSAGE, 0, MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0
            ).pack(a.mav)
            for i in range(len(frame)):
                a.sock.send(frame[i : i + 1])
                time.sleep(0.002)
            a.pump(2.0)
            b.pump(0.5)
            acks = [m for m in a.got if m.get_type() == "COMMAND_ACK"]
            assert acks and acks[0].command == MAV_CMD_REQUEST_MESSAGE and acks[0].result == 0
            assert "AUTOPILOT_VERSION" in a.types()
            assert "COMMAND_ACK" not in b.types()  # the answer went to its sender alone
            for c in (a, b):  # both get the streams
                assert {"HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED"} <= c.types(), c.types()
        finally:
            a.close()
            b.close()
        gs = Proc(
            ["groundstation", "--link", f"tcp:127.0.0.1:{port}", "--timeout", "20", "status"],
            "gs",
        )
        wait_for(lambda: not gs.alive(), 60, "gs status")
        assert gs.p.returncode == 0, gs.output + ap.output
    stats = _link_stats(ap)
    assert stats["connections"] >= 3 and stats["bad_packets"] == 0, stats


def _try_connect(port: int) -> TcpClient | None:
    try:
        return TcpClient(port)
    except OSError:
        return None


def test_the_autopilot_as_a_tcp_client_of_a_listening_gs() -> None:
    """`--gcs tcp:` (the autopilot connects, again every second until someone listens) with
    `gs --link tcpin:` listening; no plant needed for the vehicle's status."""
    port = free_tcp_port()
    ap = Proc(
        ["autopilot", "--plant", f"udpout:127.0.0.1:{free_udp_port()}", "--gcs",
         f"tcp:127.0.0.1:{port}", "--api", "none", "--no-zenoh"],
        "autopilot",
    )  # fmt: skip
    with running(ap):
        gs = Proc(
            ["groundstation", "--link", f"tcpin:127.0.0.1:{port}", "--timeout", "20", "status"],
            "gs",
        )
        wait_for(lambda: not gs.alive(), 60, "gs status")
        assert gs.p.returncode == 0, gs.output + ap.output
        assert "disarmed" in gs.output, gs.output
    stats = _link_stats(ap)
    assert stats["connections"] == 1 and stats["received"] > 0, stats


def test_gs_sitl_passes_a_serial_gcs_link_through_to_the_autopilot(tmp_path) -> None:
    """`gs sitl --gcs serial:DEV:57600`: the launcher hands the link to the autopilot, sees it
    ready on the API link (the line's other end is the operator's), and prints where gs goes;
    `gs --link serial:<other end>:57600 status` then reads the vehicle over the radio line."""
    pair = PtyPair(baud=BAUD)
    api = free_udp_port()
    sitl = Proc(
        ["groundstation", "--timeout", "60", "sitl", "--gcs", f"serial:{pair.a_name}:{BAUD}",
         "--plant-port", str(free_udp_port()), "--api-port", str(api), "--zenoh-port",
         str(free_tcp_port()), "--speed-factor", "max", "--log-dir", str(tmp_path / "run")],
        "gs sitl", env={"COLUMNS": "300"},
    )  # fmt: skip
    try:
        with running(sitl):
            wait_for(lambda: "Ctrl-C stops" in sitl.output or not sitl.alive(), 90, "ready")
            assert "SIL stack ready" in sitl.output, sitl.output
            assert f"the other end of serial:{pair.a_name}:{BAUD}" in sitl.output, sitl.output
            gs = Proc(
                ["groundstation", "--link", f"serial:{pair.b_name}:{BAUD}", "--timeout", "20",
                 "status"],
                "gs",
            )  # fmt: skip
            wait_for(lambda: not gs.alive(), 60, "gs status over the serial line")
            assert gs.p.returncode == 0, gs.output
            assert "disarmed" in gs.output, gs.output
        log = (tmp_path / "run" / "autopilot.log").read_text()
        assert f"gcs link serial:{pair.a_name}:{BAUD}: stream budget" in log, log[-2000:]
    finally:
        pair.close()
    assert pair.a_to_b > 1000  # the autopilot's streams went over the line
