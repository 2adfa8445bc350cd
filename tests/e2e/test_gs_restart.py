"""Ground-station restarts (issue 8): the ground station dies (SIGKILL) and comes back on a
new source port; the vehicle does not notice.

One lockstep flight, hovering at 2 m after a takeoff. A `gs record` and a plain pymavlink GCS
(both on the autopilot's own GCS port, as a second ground station) are killed and restarted;
`gs status` and `gs hold` work right after; ten more "restarts" (fresh sockets that send one
HEARTBEAT each) are each served at once (that entries expire client_timeout_s, 10 s, after
a client's last frame is tests/unit/test_udp_server.py's). Then, with the GCS-loss failsafe
on (NAV_DLL_ACT = land, COM_DL_LOSS_T = 5 s), a restart faster than the timeout does not
trigger it. That a longer absence does trigger it is
tests/e2e/test_failsafes.py::test_gcs_link_loss_holds_then_lands.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.support.procs import ROOT, Proc, mavutil, wait_for
from tests.support.protocol import ARMED_FLAG, Station, takeoff, vehicle

pytestmark = pytest.mark.e2e

LOITER = (3 << 24) | (4 << 16)  # quadsil.px4modes: AUTO.LOITER
LOW = {"flight": {"takeoff_alt_m": 1.0}}
DLL_T_S = 5.0  # COM_DL_LOSS_T for the failsafe part: a plain GCS restarts in ~1-2 s here

# A plain pymavlink ground station: a GCS heartbeat at 2 Hz, a line per vehicle heartbeat.
PLAIN_GCS = """import os, sys
os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil
c = mavutil.mavlink_connection(sys.argv[1], source_system=254, source_component=190)
while True:
    c.mav.heartbeat_send(6, 8, 0, 0, 4)
    m = c.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
    if m is not None and m.get_srcSystem() == 1:
        print("heartbeat", m.custom_mode, m.base_mode, flush=True)
"""


def kill9(p: Proc) -> float:
    t = time.monotonic()
    p.p.send_signal(signal.SIGKILL)
    p.p.wait(5)
    return t


def gs(link: str, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, MAVLINK20="1", COLUMNS="160")
    cmd = [sys.executable, "-m", "groundstation", "--sysid", "1", "--link", link, *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60, cwd=ROOT, env=env)


class Recorder:
    """`gs record OUT --no-zenoh` on the vehicle's GCS port; `hears()`: its tlog grew."""

    def __init__(self, link: str, out: Path) -> None:
        self.tlog = out.with_name(out.name + ".tlog")
        self.proc = Proc(["groundstation", "--sysid", "1", "--link", link,
                          "record", str(out), "--no-zenoh"], out.name)  # fmt: skip

    def heartbeats(self) -> int:
        """Vehicle HEARTBEATs in the tlog so far (flushed every 0.5 s)."""
        if not self.tlog.exists():
            return 0
        log = mavutil.mavlink_connection(str(self.tlog), dialect="common")
        n = 0
        while (m := log.recv_match(type="HEARTBEAT")) is not None:
            n += m.get_srcSystem() == 1
        log.close()
        return n


class RawClient:
    """A ground station in one datagram: a fresh socket (new source port) sends one GCS
    HEARTBEAT and then only listens; `received()` counts what the vehicle sends it."""

    def __init__(self, vehicle_addr: tuple[str, int], st: Station) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        msg = st.mav.heartbeat_encode(6, 8, 0, 0, 4)
        self.sock.sendto(msg.pack(st.mav), vehicle_addr)
        self.sent = time.monotonic()

    def received(self) -> int:
        n = 0
        while True:
            try:
                self.sock.recv(65535)
            except BlockingIOError:
                return n
            n += 1

    def close(self) -> None:
        self.sock.close()


def param_value(m) -> float:
    """PARAM_VALUE's value; INT32 parameters (type 6) are carried bytewise, as PX4 does."""
    if m.param_type == 6:
        return float(struct.unpack("<i", struct.pack("<f", m.param_value))[0])
    return m.param_value


def position(st: Station) -> tuple[float, float, float]:
    m = st.latest("LOCAL_POSITION_NED")
    return (m.x, m.y, m.z)


def test_gs_restarts_go_unnoticed_and_the_client_table_stays_bounded(tmp_path) -> None:
    procs: list[Proc] = []
    raws: list[RawClient] = []
    with vehicle(tmp_path, LOW) as v:
        st = v.st
        try:
            takeoff(st, 2.0)
            (vehicle_addr,) = st.conn.clients  # where the vehicle sends from: its GCS port
            link = f"udpout:127.0.0.1:{vehicle_addr[1]}"
            p0 = position(st)
            c0 = st.cursor()

            # gs record: killed, restarted on a new port; the new one hears the vehicle
            rec = None
            for i in range(2):
                if rec is not None:
                    kill9(rec.proc)
                rec = Recorder(link, tmp_path / f"rec{i}")
                procs.append(rec.proc)
                wait_for(lambda r=rec: r.heartbeats() >= 2, 30, f"rec{i}\n{rec.proc.output}")
            # a plain pymavlink GCS: the same
            script = tmp_path / "plain_gcs.py"
            script.write_text(PLAIN_GCS)
            plain = None
            for _ in range(2):
                if plain is not None:
                    kill9(plain)
                plain = Proc([str(script), link], "plain gcs", module=False)
                procs.append(plain)
                wait_for(lambda p=plain: len(p.lines) >= 2, 30, f"plain gcs\n{plain.output}")
            hb = plain.lines[-1].split()
            assert int(hb[1]) == LOITER and int(hb[2]) & ARMED_FLAG, plain.lines

            # right after: a new gs gets the vehicle's state and its command is ACKed
            r = gs(link, "status", "--json")
            assert r.returncode == 0, r.stderr
            s = json.loads(r.stdout)
            assert s["armed"] is True and s["mode"] == "AUTO.LOITER", s
            assert s["link"]["messages_per_s"] > 20  # the full stream to a brand-new client
            r = gs(link, "hold")
            assert r.returncode == 0, r.stdout + r.stderr

            # ten more restarts on new source ports: each is served at once
            for _ in range(10):
                raws.append(RawClient(vehicle_addr, st))
                wait_for(lambda c=raws[-1]: c.received() > 0, 5, "the stream to a new client")

            # --- the GCS-loss failsafe on (the two live ground stations heartbeating); both
            # die, a plain GCS (the quickest to start) is back before COM_DL_LOSS_T
            assert param_value(st.param_set("NAV_DLL_ACT", 3)) == 3  # land
            assert param_value(st.param_set("COM_DL_LOSS_T", DLL_T_S)) == DLL_T_S
            c_fs = st.cursor()
            t_kill = kill9(rec.proc)
            kill9(plain)
            plain = Proc([str(script), link], "plain gcs", module=False)
            procs.append(plain)
            wait_for(lambda: plain.lines, 30, f"plain gcs\n{plain.output}")
            gap = time.monotonic() - t_kill  # an upper bound on the heartbeat gap
            assert gap < DLL_T_S, f"the restart took {gap:.1f} s: machine too loaded"
            time.sleep(max(0.0, t_kill + DLL_T_S + 1.0 - time.monotonic()))

            # --- what the vehicle did meanwhile: nothing
            texts = st.texts(c0)
            assert not any("lost" in t.lower() or "failsafe" in t.lower() for t in texts), texts
            hbs = st.since(c_fs, "HEARTBEAT")
            assert hbs and all(m.custom_mode == LOITER and m.base_mode & ARMED_FLAG for m in hbs)
            p1 = position(st)
            assert math.dist(p0, p1) < 0.1, (p0, p1)

            # the client table's bound (entries expire client_timeout_s after a client's last
            # frame) is tests/unit/test_udp_server.py's: waiting out 10 s here costs the suite
            n0 = len(plain.lines)  # the live GCS is still served
            wait_for(lambda: len(plain.lines) > n0, 5, "the live GCS still hears the vehicle")
            print(f"gs restart: heartbeat gap < {gap:.2f} s, hover moved {math.dist(p0, p1):.3f} m")
        finally:
            for c in raws:
                c.close()
            for p in procs:
                p.stop()
