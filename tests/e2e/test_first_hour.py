"""The first hour of a PX4 user (issue 14): defaults that fly, refusals that say why, and a
`gs sitl` that cleans up after itself whatever signal ends it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from quadsil import supervise
from tests.conftest import free_tcp_port, free_udp_port
from tests.support.procs import Proc, process_gone, running, wait_for

pytestmark = pytest.mark.e2e
ROOT = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, MAVLINK20="1", COLUMNS="160", PYTHONUNBUFFERED="1")
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_NAV_TAKEOFF = 22
MAV_RESULT_ACCEPTED = 0


def _free_instance() -> int:
    """A PX4 SITL instance number whose ports are all free (plant 4560+i, GCS bind
    18570+i, API bind 14580+i, zenoh 7447+i): the bare programs bind exactly those."""
    for i in range(120, 250):
        ports = [supervise.Port("udp", p + i, "") for p in (4560, 18570, 14580)]
        if supervise.refuse_busy([*ports, supervise.Port("tcp", 7447 + i, "")]) is None:
            return i
    pytest.skip("no free PX4 instance port block")


class PlainGcs:
    """A plain pymavlink ground station on the vehicle's own GCS port (PX4 SITL's 18570+i),
    heartbeating as QGroundControl does."""

    def __init__(self, port: int) -> None:
        self.c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                            source_component=190, dialect="common")  # fmt: skip
        self.c.mav.robust_parsing = True
        self.texts: list[str] = []
        self._hb = 0.0

    def recv(self, types, timeout: float):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if time.monotonic() - self._hb > 0.5:
                self.c.mav.heartbeat_send(6, 8, 0, 0, 4)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID
                self._hb = time.monotonic()
            m = self.c.recv_match(blocking=True, timeout=0.2)
            if m is None:
                continue
            if m.get_type() == "STATUSTEXT":
                self.texts.append(m.text)
            if m.get_type() in types:
                return m
        return None

    def command(self, sysid: int, cmd: int, *p: float, timeout: float = 5.0):
        params = list(p) + [0.0] * (7 - len(p))
        self.c.mav.command_long_send(sysid, 1, cmd, 0, *params)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = self.recv(["COMMAND_ACK"], end - time.monotonic())
            if m is not None and m.command == cmd:
                return m
        return None

    def close(self) -> None:
        self.c.close()


def test_bare_simplant_and_autopilot_arm_and_take_off() -> None:
    # No option but PX4's instance number (its port block, so parallel runs never collide):
    # the default scenario starts on the ground, the default speed is the default one.
    i = _free_instance()
    plant = Proc(["simplant", "--instance", str(i)], "simplant")
    ap = Proc(["autopilot", "--instance", str(i), "--no-zenoh"], "autopilot")
    gcs = PlainGcs(18570 + i)
    sysid = i + 1
    with running(plant, ap):
        try:
            assert gcs.recv(["HEARTBEAT"], 30.0) is not None, ap.output
            end = time.monotonic() + 60.0
            ack = None
            while time.monotonic() < end:  # retry while the estimator aligns (pre-arm fails)
                ack = gcs.command(sysid, MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
                if ack is not None and ack.result == MAV_RESULT_ACCEPTED:
                    break
                gcs.recv(["HEARTBEAT"], 0.5)
            assert ack is not None and ack.result == MAV_RESULT_ACCEPTED, gcs.texts
            ack = gcs.command(sysid, MAV_CMD_NAV_TAKEOFF, *([0.0] * 6), float("nan"))
            assert ack is not None and ack.result == MAV_RESULT_ACCEPTED, gcs.texts
            # MIS_TAKEOFF_ALT (2.5 m) above home: up past 2 m
            end = time.monotonic() + 60.0
            alt = 0.0
            while time.monotonic() < end and alt < 2.0:
                m = gcs.recv(["GLOBAL_POSITION_INT"], 1.0)
                if m is not None:
                    alt = m.relative_alt * 1e-3
            assert alt >= 2.0, f"relative altitude {alt} m; {gcs.texts}"
        finally:
            gcs.close()


def test_refused_arm_says_why_on_console_and_in_statustext() -> None:
    # The paper's air start: in free fall the estimator cannot align, so arming is refused;
    # the ground station and the autopilot's console both get PX4's "Preflight Fail: ...".
    i = _free_instance()
    plant = Proc(["simplant", "--instance", str(i), "--scenario", "paper"], "simplant")
    ap = Proc(["autopilot", "--instance", str(i), "--no-zenoh"], "autopilot")
    gcs = PlainGcs(18570 + i)
    with running(plant, ap):
        try:
            hb = gcs.recv(["HEARTBEAT"], 30.0)
            assert hb is not None, ap.output
            ack = gcs.command(hb.get_srcSystem(), MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            assert ack is not None and ack.result != MAV_RESULT_ACCEPTED
            gcs.recv(["NEVER"], 1.0)  # collect the STATUSTEXT that follows the ACK
            fails = [t for t in gcs.texts if t.startswith("Preflight Fail: estimator:")]
            assert fails, gcs.texts
            wait_for(lambda: "Preflight Fail: estimator:" in ap.output, 5.0, "console line")
        finally:
            gcs.close()


# --- gs sitl cleans up after itself -----------------------------------------------------
def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(x) for x in f.read().split()]
    except FileNotFoundError:
        return []


def _sitl(ports: dict[str, int], logs: Path) -> list[str]:
    return [sys.executable, "-m", "groundstation", "sitl", "--speed-factor", "max",
            "--plant-port", str(ports["plant"]), "--gcs-port", str(ports["gcs"]),
            "--vehicle-gcs-port", str(ports["vgcs"]), "--zenoh-port", str(ports["zenoh"]),
            "--api-port", "0", "--log-dir", str(logs)]  # fmt: skip


def _started(logs: Path) -> bool:
    """Both children past their start-up (their first line printed, signal handlers set)."""
    try:
        return ("simplant: link" in (logs / "simplant.log").read_text()
                and "autopilot: sysid" in (logs / "autopilot.log").read_text())  # fmt: skip
    except FileNotFoundError:
        return False


def _bound(ports: dict[str, int]) -> list[supervise.Port]:
    return [supervise.Port("udp", ports["plant"], "simplant"),
            supervise.Port("udp", ports["vgcs"], "autopilot GCS"),
            supervise.Port("tcp", ports["zenoh"], "autopilot zenoh")]  # fmt: skip


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGKILL])
def test_gs_sitl_ended_by_a_signal_leaves_no_process_and_no_port(tmp_path, sig: int) -> None:
    ports = {"plant": free_udp_port(), "gcs": free_udp_port(), "vgcs": free_udp_port(),
             "zenoh": free_tcp_port()}  # fmt: skip
    logs = tmp_path / "logs"
    gs = subprocess.Popen(_sitl(ports, logs), cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE, text=True)  # fmt: skip
    kids: list[int] = []
    try:
        # both children up and every port they bind taken
        wait_for(lambda: len(_children(gs.pid)) == 2 or gs.poll() is not None, 30.0, "children")
        kids = _children(gs.pid)
        assert len(kids) == 2, gs.stderr.read() if gs.poll() is not None else kids
        wait_for(lambda: all(supervise.port_taken(p.kind, p.number) for p in _bound(ports))
                 and _started(logs), 60.0, "the children's ports bound, both running")  # fmt: skip
        if sig == signal.SIGTERM:
            # a second stack on the same ports and log folder is refused, the first untouched
            log_before = (logs / "autopilot.log").read_text()
            r = subprocess.run(_sitl(ports, logs), cwd=ROOT, env=ENV, capture_output=True,
                               text=True, timeout=60)  # fmt: skip
            assert r.returncode != 0
            assert "in use" in r.stdout + r.stderr, r.stdout + r.stderr
            assert (logs / "autopilot.log").read_text().startswith(log_before)
        gs.send_signal(sig)
        gs.wait(30)
        assert wait_for(lambda: all(process_gone(k) for k in kids), 20.0, "children gone")
        assert wait_for(lambda: supervise.refuse_busy(_bound(ports)) is None, 10.0, "ports free")
    finally:
        if gs.poll() is None:
            gs.kill()
            gs.wait(5)
        for k in kids:
            if not process_gone(k):
                os.kill(k, signal.SIGKILL)
    if sig != signal.SIGKILL:  # stopped in order: each child wrote its own last words
        assert gs.returncode == 0, gs.stderr.read()
        assert "simplant: stats" in (logs / "simplant.log").read_text()
        assert "autopilot: stopped" in (logs / "autopilot.log").read_text()


@pytest.mark.serial
def test_gs_sitl_speed_factor_1_holds_simulated_time_to_wall_time() -> None:
    # 10 s here (the suite's budget); the 30 s figures at 1x and 5x: docs/timing.md
    from bench.bench_speed_factor import measure

    r = measure("1", 10.0)
    # pacing never lets lockstep run ahead of the wall clock (unpaced it runs 3-7x)
    assert r["sim_per_wall"] <= 1.02, r
    # and, where the machine let the stack keep up (the plant had to wait: it slept), the
    # pace is real time within 2 %; a machine too loaded to reach 1x says so in the figures
    if r["paced_sleep_s"] > 0.2 * r["wall_s"]:
        assert r["sim_per_wall"] >= 0.98, r
