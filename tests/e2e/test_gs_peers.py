"""`gs` flies real autopilots nobody here wrote: PX4 SITL (SIH, its own physics) and
ArduCopter SITL, through take-off, goto, a figure-8 streamed from gs, and land.

Each step is a `gs` process as an operator would type it; between steps an independent plain
pymavlink client (this file's `Observer`, not gs code) checks the effect on the vehicle:
altitude, position from home, mode, armed state. The trajectory is streamed from gs (neither
vehicle has quadsil's MAV_CMD_USER_1): gs prints its tracking error, and the error must stay
well under the shape's size (a vehicle that stood still would be off by the full size).

Peers from tests/peers.py (instances px4_sih_gs, arducopter_gs); skipped where absent.
Bad input with no peer at all: a vehicle in a dialect gs does not know, a TCP peer that is
not there.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from pymavlink import mavutil

from tests import peers
from tests.conftest import free_tcp_port, free_udp_port

pytestmark = pytest.mark.e2e
ROOT = Path(__file__).resolve().parents[2]

TAKEOFF_M = 3.0
GOTO_NEU = (2.0, 1.0, 3.0)
GOTO_TOL_M = 0.5  # the bound
FIG8_SIZE_M = 2.0
# ArduCopter --speedup / PX4_SIM_SPEED_FACTOR: faster than real time, but slow enough that
# a 20 Hz-of-vehicle-time stream from one Python process keeps up on a busy 2-core machine.
ARDU_SPEEDUP = 10.0
PX4_SPEED = 1.0  # PX4's own loop lags at 2x on a loaded 2-core machine (overshoots seen)


def run_gs(url: str, *args: str, timeout_s: float = 180.0, sysid: int = 1):
    env = dict(os.environ, MAVLINK20="1", COLUMNS="200")
    return subprocess.run(
        [sys.executable, "-m", "groundstation", "--link", url, "--sysid", str(sysid),
         "--timeout", "20", *args],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout_s,
    )  # fmt: skip


def ok(r: subprocess.CompletedProcess) -> str:
    assert r.returncode == 0, f"exit {r.returncode}\nstdout: {r.stdout}\nstderr: {r.stderr}"
    return r.stdout


class Observer:
    """A plain pymavlink client: opens the link, asks ArduPilot for telemetry, reads."""

    def __init__(self, url: str) -> None:
        self.m = mavutil.mavlink_connection(url, source_system=254, source_component=190)
        self.last: dict[str, object] = {}
        hb = self.m.wait_heartbeat(timeout=30)
        assert hb is not None, f"observer: no heartbeat on {url}"
        self.m.mav.heartbeat_send(6, 8, 0, 0, 4)
        if hb.autopilot == 3:
            self.m.mav.request_data_stream_send(hb.get_srcSystem(), 1, 0, 10, 1)
        self.m.mav.command_long_send(hb.get_srcSystem(), 1, 512, 0, 242, 0, 0, 0, 0, 0, 0)

    def wait(self, pred, timeout_s: float, what: str):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            msg = self.m.recv_match(blocking=True, timeout=0.2)
            if msg is None or msg.get_srcComponent() != 1:
                continue
            self.last[msg.get_type()] = msg
            if pred(self):
                return
        hb = self.last.get("HEARTBEAT")
        raise AssertionError(
            f"observer: timed out waiting for {what}; position from home {self.neu_from_home()}, "
            f"heartbeat {hb}"
        )

    def neu_from_home(self) -> tuple[float, float, float] | None:
        lp, hp = self.last.get("LOCAL_POSITION_NED"), self.last.get("HOME_POSITION")
        if lp is None or hp is None:
            return None
        return (lp.x - hp.x, lp.y - hp.y, hp.z - lp.z)

    def close(self) -> None:
        self.m.close()


def observe(url: str, pred, timeout_s: float, what: str) -> Observer:
    o = Observer(url)
    try:
        o.wait(pred, timeout_s, what)
    finally:
        o.close()
    return o


def armed(o: Observer) -> bool | None:
    hb = o.last.get("HEARTBEAT")
    return None if hb is None else bool(hb.base_mode & 128)


@dataclass
class Peer:
    name: str
    url: str
    sysid: int = 1


@pytest.fixture(scope="module")
def px4_sih(tmp_path_factory) -> Iterator[Peer]:
    i = peers.INSTANCES["px4_sih_gs"]
    work = tmp_path_factory.mktemp("px4_sih_gs")
    # PX4 disarms COM_DISARM_PRFLT (10 s of its time) after an arm with no take-off: at the
    # speed factor, about what two gs processes take to start on a busy machine. -1 = never.
    with peers.px4("sihsim_quadx", i, work, speed_factor=PX4_SPEED,
                   params={"COM_DISARM_PRFLT": -1}):  # fmt: skip
        yield Peer("PX4", f"udpin:127.0.0.1:{14540 + i}", sysid=i + 1)


@pytest.fixture(scope="module")
def arducopter(tmp_path_factory) -> Iterator[Peer]:
    i = peers.INSTANCES["arducopter_gs"]
    work = tmp_path_factory.mktemp("arducopter_gs")
    with peers.arducopter(i, work, speedup=ARDU_SPEEDUP):
        yield Peer("ArduPilot", f"tcp:127.0.0.1:{5760 + 10 * i}")


def _fly(peer: Peer) -> None:
    url = peer.url

    def gs(*args: str):  # this peer's system id
        return run_gs(*args, sysid=peer.sysid)

    st = json.loads(ok(gs(url, "status", "--json")))
    assert st["autopilot"] == peer.name
    assert st["armed"] is False
    if peer.name == "ArduPilot":
        # ArduCopter disarms itself DISARM_DELAY s after arming without a take-off: at
        # --speedup that is under the time two gs processes take to start. 0 = never.
        ok(gs(url, "param", "set", "DISARM_DELAY", "0"))
    ok(gs(url, "arm", "--wait", "120"))
    ok(gs(url, "takeoff", str(TAKEOFF_M), "--wait"))

    def holding(o: Observer) -> bool:  # the hold after the climb (an overshoot settles)
        gp = o.last.get("GLOBAL_POSITION_INT")
        return gp is not None and abs(gp.relative_alt / 1000.0 - TAKEOFF_M) < 0.5

    observe(url, holding, 20, f"holding {TAKEOFF_M} m above home")

    ok(gs(url, "goto", *(str(v) for v in GOTO_NEU)))

    def at_goto(o: Observer) -> bool:
        p = o.neu_from_home()
        return p is not None and math.dist(p, GOTO_NEU) < GOTO_TOL_M

    observe(url, at_goto, 60, f"within {GOTO_TOL_M} m of {GOTO_NEU}")
    # gs watch without zenoh telemetry: the MAVLink view (issue 17)
    out = ok(gs(url, "watch", "--source", "mavlink", "--duration", "1.5"))
    screen = out[out.rindex("MAVLink view") :]
    assert peer.name in out and "ARMED" in screen and "position N E U from home" in screen, out

    out = ok(gs(url, "trajectory", "figure8", "--size", str(FIG8_SIZE_M), "--rate", "0.5",
                "--wait"))  # fmt: skip
    assert "streamed" in out and "trajectory done" in out, out
    m = re.search(r"tracking error p50 ([\d.]+) m, p95 ([\d.]+) m, max ([\d.]+) m", out)
    assert m, out
    p50, p95, worst = (float(x) for x in m.groups())
    # Standing still would be off by up to the shape's size (2 m), p50 ~1.2 m: following it,
    # by a lag. PX4 SIH's lag comes in two kinds from run to run (p95 ~0.9 m, or 1.35 m with
    # max 1.40 m, the latter at idle as under load, session 4 and 5; not investigated), so the
    # bounds on p95 and max leave room for it and p50 is what tells following from standing.
    assert p95 < 0.75 * FIG8_SIZE_M, out
    assert worst < 0.85 * FIG8_SIZE_M and p50 < 0.5 * FIG8_SIZE_M, out
    hold = "AUTO.LOITER" if peer.name == "PX4" else "GUIDED"
    st = json.loads(ok(gs(url, "status", "--json")))
    assert st["mode"] == hold and st["armed"], st

    # The figure-8 ends at its origin: where the vehicle was when it started, itself within
    # GOTO_TOL_M of the goto point; the hold after it adds the same again at most.
    def at_end(o: Observer) -> bool:
        p = o.neu_from_home()
        return p is not None and math.dist(p, GOTO_NEU) < 2 * GOTO_TOL_M

    observe(url, at_end, 30, "back at the figure-8's origin (its end point)")

    ok(gs(url, "land", "--wait"))
    o = observe(url, lambda o: armed(o) is False, 30, "disarmed")
    alt = o.last.get("GLOBAL_POSITION_INT")
    # on the ground again, by the vehicle's own estimate: PX4 SIH's EKF2 altitude wanders
    # over a flight (-1.13 m after one landing, in a run where it had landed and disarmed)
    ground_tol_m = 1.5 if peer.name == "PX4" else 0.5
    assert alt is None or abs(alt.relative_alt / 1000.0) < ground_tol_m, alt
    if peer.name == "PX4":  # PX4 logged the flight (ULog); the download is the unit tests'
        listed = ok(gs(url, "log", "list"))
        assert re.search(r"│ 0 +│ [1-9]\d+ ", listed), listed


def test_gs_flies_px4_sih(px4_sih: Peer) -> None:
    _fly(px4_sih)


def test_gs_flies_arducopter(arducopter: Peer) -> None:
    _fly(arducopter)


# --- bad input, no peer needed --------------------------------------------------------------
def _fake_vehicle(port: int, autopilot: int, stop: threading.Event) -> None:
    m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                   source_component=1)  # fmt: skip
    while not stop.is_set():
        m.mav.heartbeat_send(2, autopilot, 0, 0, 3)
        stop.wait(0.2)
    m.close()


def test_a_vehicle_in_an_unknown_dialect_gets_exit_2_with_the_reason() -> None:
    port = free_udp_port()
    stop = threading.Event()
    t = threading.Thread(target=_fake_vehicle, args=(port, 4, stop), daemon=True)
    t.start()
    try:
        url = f"udpin:127.0.0.1:{port}"
        t0 = time.monotonic()
        r = run_gs(url, "arm", timeout_s=60)
        assert r.returncode == 2, (r.stdout, r.stderr)
        assert "MAV_AUTOPILOT_OPENPILOT" in r.stderr and "does not speak" in r.stderr
        assert time.monotonic() - t0 < 15  # no COMMAND_ACK timeout: refused before sending
        r = run_gs(url, "mode", "hold", timeout_s=60)
        assert r.returncode == 2, (r.stdout, r.stderr)
        st = json.loads(ok(run_gs(url, "status", "--json", timeout_s=60)))  # status still works
        assert st["autopilot"] == "MAV_AUTOPILOT_OPENPILOT" and st["mode"] == "custom 0x00000000"
    finally:
        stop.set()
        t.join(5)


def test_a_tcp_peer_that_is_not_there_is_an_error_at_once() -> None:
    port = free_tcp_port()  # free: nothing listens
    t0 = time.monotonic()
    r = run_gs(f"tcp:127.0.0.1:{port}", "status", timeout_s=60)
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert "nothing listens there" in r.stderr and "Traceback" not in r.stderr
    assert time.monotonic() - t0 < 15
