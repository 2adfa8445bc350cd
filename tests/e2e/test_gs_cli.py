"""`gs` commands against the real simplant + autopilot processes (lockstep, hover scenario).

Each command runs as its own `gs` process, as an operator would type it; the effect on the
vehicle is checked independently of gs, on the autopilot's zenoh telemetry (status: armed,
mode; state: the plant's ground truth). The tests share one SIL stack and run in file order
(a flight: on the ground, arm, take off, goto, trajectory with a recording, hold, land).
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from groundstation.link import port_in_use
from groundstation.record import TelemetrySubscriber
from groundstation.sitl import Sitl, SitlConfig
from quadsil import supervise
from tests.conftest import free_tcp_port, free_udp_port

pytestmark = pytest.mark.e2e
ROOT = Path(__file__).resolve().parents[2]


def _fallback_sysid() -> int:
    """A system id whose PX4-style GCS port (18570 + sysid - 1) is free here, so the stack's
    autopilot listens exactly where a second gs falls back to by default."""
    for sysid in range(2, 250):
        if not port_in_use("127.0.0.1", 18570 + sysid - 1):
            return sysid
    raise RuntimeError("no free port in 18571..18818")


SYSID = _fallback_sysid()


class Stack:
    def __init__(self, tmp: Path) -> None:
        self.cfg = SitlConfig(
            sysid=SYSID,
            scenario="hover",
            speed_factor="max",  # the suite runs lockstep unpaced
            seed=2,
            plant_port=free_udp_port(),
            gcs_port=free_udp_port(),
            api_port=None,
            gcs_bind_port=None,  # 18570 + sysid - 1
            api_bind_port=free_udp_port(),
            zenoh_port=free_tcp_port(),
            log_dir=tmp / "logs",
            flight_log=True,  # as `gs sitl` (its default): a ULog of the flight below
        )
        self.sitl = Sitl(self.cfg).start()
        self.link = self.cfg.gcs_listen_url
        self.latest: dict[str, dict] = {}
        self.sources: list[str] = []
        self._lock = threading.Lock()
        self.z = TelemetrySubscriber(SYSID, connect=[self.cfg.zenoh_endpoint], callback=self._on)

    def _on(self, key: str, doc: dict) -> None:
        topic = key.rsplit("/", 1)[-1]
        with self._lock:
            self.latest[topic] = doc
            if topic == "reference" and (not self.sources or self.sources[-1] != doc["source"]):
                self.sources.append(doc["source"])

    def get(self, topic: str) -> dict:
        with self._lock:
            return dict(self.latest.get(topic) or {})

    def truth_enu(self) -> list[float]:
        st = self.get("state")
        return (st.get("truth") or st.get("estimate") or {}).get("position_m") or [math.nan] * 3

    def wait(self, pred, timeout_s: float, what: str) -> None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if pred():
                return
            time.sleep(0.05)
        raise AssertionError(f"timed out waiting for {what}; status {self.get('status')}, "
                             f"position {self.truth_enu()}")  # fmt: skip

    def sim_speed(self, wall_s: float = 2.0) -> float:
        """Simulated seconds per wall second now, from the telemetry's timestamps."""
        def t() -> float:
            return float(self.get("state").get("t_s") or math.nan)

        self.wait(lambda: math.isfinite(t()), 10, "state telemetry")
        t0, w0 = t(), time.monotonic()
        time.sleep(wall_s)
        return max(0.05, (t() - t0) / (time.monotonic() - w0))

    def close(self) -> None:
        self.z.close()
        self.sitl.stop()


def gs(*args: str, link: str | None = None, timeout: float = 90.0, gtimeout: float = 10.0):
    env = dict(os.environ, MAVLINK20="1", COLUMNS="160")
    cmd = [sys.executable, "-m", "groundstation", "--sysid", str(SYSID), "--timeout", str(gtimeout)]
    if link:
        cmd += ["--link", link]
    return subprocess.run(
        [*cmd, *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT, env=env
    )


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    s = Stack(tmp_path_factory.mktemp("gs_stack"))
    try:
        s.wait(lambda: s.get("status").get("estimator_healthy"), 60, "a healthy estimator")
        yield s
    finally:
        s.close()


def test_status_on_the_ground(stack) -> None:
    r = gs("status", "--json", link=stack.link)
    assert r.returncode == 0, r.stderr
    st = json.loads(r.stdout)
    assert st["armed"] is False and st["mode"] == "AUTO.LOITER"
    assert st["link"]["messages_per_s"] > 20  # heartbeat + 30 Hz position + 50 Hz attitude
    n, e, u = st["position_neu_m"]
    x, y, z = stack.truth_enu()
    assert abs(n - y) < 0.3 and abs(e - x) < 0.3 and abs(u - z) < 0.3  # NED -> NEU -> ENU


def test_takeoff_while_disarmed_is_rejected(stack) -> None:
    r = gs("takeoff", "3", link=stack.link)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "rejected" in r.stderr
    assert stack.get("status").get("armed") is False


def test_arm_and_takeoff(stack) -> None:
    r = gs("arm", "--wait", "30", link=stack.link, timeout=60)
    assert r.returncode == 0, r.stderr
    stack.wait(lambda: stack.get("status").get("armed") is True, 5, "armed on zenoh")
    r = gs("takeoff", "3", "--wait", link=stack.link)
    assert r.returncode == 0, r.stderr
    assert "holding" in r.stdout
    # The hold after the climb: the EKF's vertical accuracy (0.15 m) bounds the true altitude.
    stack.wait(lambda: abs(stack.truth_enu()[2] - 3.0) < 0.2, 10, "3 m above home")


def test_goto_north_east_up(stack) -> None:
    r = gs("goto", "2", "1", "3.5", link=stack.link)
    assert r.returncode == 0, r.stderr
    # X north = ENU y, Y east = ENU x, Z up = ENU z
    target = (1.0, 2.0, 3.5)
    stack.wait(lambda: math.dist(stack.truth_enu(), target) < 0.25, 30, f"ENU {target}")


def test_offboard_setpoints_from_stdin(stack) -> None:
    # The hold is wall time (a stream from the outside world, at any speed factor), and the
    # vehicle needs ~3 simulated s for the last 1.1 m. The stack's speed is measured here, so
    # the last setpoint is held for 6 simulated s whatever the machine's load (a fixed 1.5 s
    # or 5 s failed at load 10, where lockstep ran below 1x).
    speed = stack.sim_speed()
    last_hold_s = max(3.0, 6.0 / speed)
    env = dict(os.environ, MAVLINK20="1")
    r = subprocess.run(
        [sys.executable, "-m", "groundstation", "--sysid", str(SYSID), "--link", stack.link,
         "offboard", "-",
         "--hold", "1.5"],
        input=f"1 0 3\n1 -1 3.5 0 {last_hold_s:.1f}  # north east up yaw hold\n",
        capture_output=True, text=True, timeout=60 + 2 * last_hold_s, cwd=ROOT, env=env,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "setpoint 2/2" in r.stdout
    target = (-1.0, 1.0, 3.5)  # N 1, E -1, U 3.5 in ENU
    stack.wait(lambda: math.dist(stack.truth_enu(), target) < 0.3, 20,
               f"ENU {target} (stack at {speed:.2f}x, held {last_hold_s:.1f} s)")  # fmt: skip
    assert stack.get("status").get("mode") in ("hold", "AUTO.LOITER")  # gs put it back


def test_mission_upload_and_download(stack, tmp_path) -> None:
    wp = tmp_path / "wp.txt"
    wp.write_text("0 0 3\n3 0 3\n3 3 4 90\n")
    r = gs("mission", "upload", str(wp), link=stack.link, gtimeout=3)
    assert r.returncode == 0, r.stderr
    back = tmp_path / "back.wpl"
    r = gs("mission", "download", str(back), link=stack.link)
    assert r.returncode == 0, r.stderr
    rows = back.read_text().splitlines()
    assert rows[0] == "QGC WPL 110" and len(rows) == 4
    assert float(rows[3].split("\t")[10]) == pytest.approx(stack_home_alt(stack) + 4.0, abs=0.05)


def stack_home_alt(stack) -> float:
    return 488.0  # the hover scenario's home, PX4 SITL's


def test_param_set_and_get(stack) -> None:
    r = gs("param", "set", "MIS_TAKEOFF_ALT", "4.5", link=stack.link, gtimeout=3)
    assert r.returncode == 0, r.stderr
    r = gs("param", "get", "MIS_TAKEOFF_ALT", link=stack.link)
    assert r.returncode == 0 and "MIS_TAKEOFF_ALT = 4.5" in r.stdout, r.stdout + r.stderr
    r = gs("param", "set", "MIS_TAKEOFF_ALT", "nan", link=stack.link)
    assert r.returncode == 1 and "rejected" in r.stderr, r.stdout + r.stderr
    # meaning, unit and range from the vehicle's component metadata (MAVLink FTP), and a
    # value outside that range refused before it is sent (issue 20)
    r = gs("param", "list", "MIS_TAKEOFF", link=stack.link)
    assert r.returncode == 0, r.stdout + r.stderr
    row = next(line for line in r.stdout.splitlines() if "MIS_TAKEOFF_ALT" in line)
    assert "takeoff altitude" in row and " m " in row and "[0.3, 100]" in row, r.stdout
    r = gs("param", "set", "MIS_TAKEOFF_ALT", "1000", link=stack.link)
    assert r.returncode == 2 and "above the maximum 100 m; not sent" in r.stderr, r.stderr
    r = gs("param", "get", "MIS_TAKEOFF_ALT", link=stack.link)
    assert "MIS_TAKEOFF_ALT = 4.5" in r.stdout, r.stdout + r.stderr


def test_trajectory_while_recording_then_plot(stack, tmp_path) -> None:
    out = tmp_path / "rec"
    rec = supervise.spawn(
        [sys.executable, "-m", "groundstation", "--sysid", str(SYSID), "--link", stack.link,
         "--zenoh-connect", stack.cfg.zenoh_endpoint, "record", str(out)],
        cwd=ROOT, env=dict(os.environ, MAVLINK20="1"),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        tlog = Path(str(out) + ".tlog")
        stack.wait(lambda: tlog.exists() and tlog.stat().st_size > 0, 15, "the recorder")
        # The recorder holds the GCS port: this gs finds it taken and falls back, by itself,
        # to the autopilot's own GCS port 18570 + sysid - 1.
        r = gs("trajectory", "circle", "--size", "1", "--duration", "6", "--wait", link=stack.link)
        assert r.returncode == 0, r.stderr
        assert f"talking to the vehicle on udpout:127.0.0.1:{18570 + SYSID - 1}" in r.stderr
        assert "trajectory done" in r.stdout
        assert "AUTO.TRAJECTORY" in stack.sources or "circle" in stack.sources, stack.sources
        assert stack.get("status").get("mode") in ("hold", "AUTO.LOITER")
    finally:
        rerr = supervise.finish(rec, 15.0, signal.SIGINT)
    assert rec.returncode == 0, rerr
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(out) + ".tlog", dialect="common")
    kinds = set()
    while (m := log.recv_match()) is not None:
        kinds.add(m.get_type())
    log.close()
    assert {"HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE"} <= kinds
    r = gs("plot", str(out) + ".telemetry.jsonl", "--out", str(tmp_path / "fig"))
    assert r.returncode == 0, r.stderr
    metrics = json.loads((tmp_path / "fig" / "rec_metrics.json").read_text())
    circle = [s for s in metrics["segments"] if s["duration_s"] > 5.0 and "TRAJ" in s["source"]]
    assert circle, metrics["segments"]
    # a 1 m circle in 6 s (1 m/s, 1.1 m/s^2) in calm air: the tracking error stays small
    assert circle[0]["max_norm_m"] < 0.3
    assert len(list((tmp_path / "fig").glob("*.png"))) >= 6  # tracking ... path3d


def test_watch_shows_live_telemetry(stack) -> None:
    r = gs("--zenoh-connect", stack.cfg.zenoh_endpoint, "watch", "--duration", "1.5")
    assert r.returncode == 0, r.stderr
    assert "tracking" in r.stdout and "u1" in r.stdout and "ARMED" in r.stdout


def test_hold_then_land(stack) -> None:
    r = gs("hold", link=stack.link)
    assert r.returncode == 0, r.stderr
    r = gs("land", "--wait", link=stack.link)
    assert r.returncode == 0, r.stderr
    stack.wait(lambda: stack.get("status").get("armed") is False, 5, "disarmed on zenoh")
    assert stack.truth_enu()[2] < 0.15


def test_flight_log_listed(stack) -> None:
    """Issue 17: the stack's autopilot logged the flight above (a ULog in LOG_DIR/log, as PX4
    SITL's log/, that pyulog reads), and `gs log list` finds it over LOG_REQUEST_LIST with its
    size (the download itself is tests/unit/test_gs_logs.py's: megabytes over LOG_DATA)."""
    from pyulog import ULog

    ulgs = list((stack.cfg.log_dir / "log").rglob("*.ulg"))
    assert len(ulgs) == 1, ulgs
    assert "vehicle_state" in {d.name for d in ULog(str(ulgs[0])).data_list}
    r = gs("log", "list", link=stack.link)
    assert r.returncode == 0, r.stderr
    assert re.search(rf"│ 0 +│ {ulgs[0].stat().st_size} +│", r.stdout), r.stdout


def test_usage_errors_exit_2(tmp_path) -> None:
    r = gs("trajectory", "spiral", link="udpin:127.0.0.1:1")
    assert r.returncode == 2 and "unknown trajectory 'spiral'" in r.stderr
    bad = tmp_path / "wp.txt"
    bad.write_text("1 2 3\n4 5\n")
    r = gs("trajectory", "waypoints", str(bad))
    assert r.returncode == 2 and "wp.txt:2" in r.stderr
    r = gs("mode", "nonsense", gtimeout=1)
    assert r.returncode == 2 and "unknown mode 'nonsense'" in r.stderr


def test_no_vehicle_answers_within_the_timeout() -> None:
    # The interpreter's start-up and imports, measured the same way just before (on a busy
    # machine they alone take seconds): the rest is the 1 s wait, not gs's default 10 s.
    t0 = time.monotonic()
    assert gs("arm", "--help").returncode == 0
    startup = time.monotonic() - t0
    t0 = time.monotonic()
    r = gs("arm", link=f"udpin:127.0.0.1:{free_udp_port()}", gtimeout=1.0)
    dt = time.monotonic() - t0
    assert r.returncode == 1
    assert "no vehicle heartbeat" in r.stderr and "within 1 s" in r.stderr
    assert dt - startup < 1.0 + 4.0, (dt, startup)


def test_watch_without_telemetry_fails_clearly() -> None:
    """Neither zenoh telemetry nor, after it, a MAVLink vehicle: both said, exit 1."""
    nowhere = f"udpin:127.0.0.1:{free_udp_port()}"
    r = gs("--zenoh-connect", f"tcp/127.0.0.1:{free_tcp_port()}", "watch", link=nowhere,
           gtimeout=1.0)  # fmt: skip
    assert r.returncode == 1 and "no telemetry on zenoh" in r.stderr, r.stderr
    assert "no vehicle heartbeat" in r.stderr, r.stderr
