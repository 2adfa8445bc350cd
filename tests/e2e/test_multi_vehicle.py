"""Three vehicles in lockstep on one machine, one ground-station port, a formation (issue 9).

Each stack is a simplant + autopilot pair with its own plant port, API port, sysid and zenoh
keys; all three send their GCS traffic to the one port the test listens on, as PX4's instances
do. The formation is the same circle for everyone with a per-vehicle origin offset. Every
vehicle must track it as well as a single vehicle does, and nothing may cross between stacks.
"""

from __future__ import annotations

import csv
import json
import math
import threading
import time

import pytest
from pymavlink import mavutil

from tests.conftest import free_tcp_port, free_udp_port
from tests.support.procs import Proc, running, wait_for

pytestmark = pytest.mark.e2e

N = 3
SPACING_M = 3.0  # vehicles side by side along east
RADIUS_M, OMEGA, DURATION_S = 1.0, 0.6, 12.0
ALT_M = 2.5
TRAJECTORY_MODE = (32 << 24) | (4 << 16)  # AUTO.TRAJECTORY (quadsil.px4modes)


def test_three_vehicles_fly_a_formation(tmp_path) -> None:
    gcs_port = free_udp_port()
    stacks, logs, zports = [], [], []
    for i in range(N):
        pp, zp = free_udp_port(), free_tcp_port()
        log = tmp_path / f"plant{i}.csv"
        logs.append(log)
        zports.append(zp)
        stacks.append(Proc(["simplant", "--link", f"udpin:127.0.0.1:{pp}", "--scenario", "hover",
                            "--seed", str(i), "--log", str(log)], f"plant{i}"))  # fmt: skip
        stacks.append(Proc([
            "autopilot", "--instance", str(i), "--plant", f"udpout:127.0.0.1:{pp}",
            "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--gcs-bind", "127.0.0.1:0",
            "--api", "none", "--zenoh-listen", f"tcp/127.0.0.1:{zp}",
            "--estimator", "truth",
        ], f"autopilot{i}"))  # fmt: skip
    conn = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{gcs_port}", source_system=255, source_component=190, dialect="common"
    )
    heartbeats: dict[int, object] = {}
    acks: list = []
    reached: dict[int, float] = {}
    track: dict[tuple[int, str], dict[int, object]] = {}
    stop = threading.Event()

    def pump() -> None:
        while not stop.is_set():
            m = conn.recv_match(blocking=True, timeout=0.2)
            if m is None:
                continue
            kind = m.get_type()
            if kind == "HEARTBEAT":
                heartbeats[m.get_srcSystem()] = m
            elif kind == "COMMAND_ACK":
                acks.append((m.get_srcSystem(), m.command, m.result))
            elif kind == "NAMED_VALUE_FLOAT" and m.name == "traj_prog":
                reached[m.get_srcSystem()] = m.value
            elif kind in ("LOCAL_POSITION_NED", "POSITION_TARGET_LOCAL_NED"):
                hb = heartbeats.get(m.get_srcSystem())
                if hb is not None and hb.custom_mode == TRAJECTORY_MODE:
                    track.setdefault((m.get_srcSystem(), kind), {})[m.time_boot_ms] = m

    def command(sysid: int, cmd: int, *p: float) -> int:
        p = (*p, *[0.0] * (7 - len(p)))
        n = len(acks)
        conn.mav.command_long_send(sysid, 1, cmd, 0, *p)
        wait_for(lambda: any(a[0] == sysid and a[1] == cmd for a in acks[n:]), 10, f"ack {cmd}")
        return next(a[2] for a in acks[n:] if a[0] == sysid and a[1] == cmd)

    t = threading.Thread(target=pump, daemon=True)
    with running(*stacks):
        t.start()
        try:
            wait_for(lambda: set(heartbeats) == {1, 2, 3}, 40, "three sysids on one GCS port")
            conn.mav.heartbeat_send(6, 8, 0, 0, 4)
            for s in (1, 2, 3):
                wait_for(lambda s=s: command(s, 400, 1) == 0, 30, f"arm {s}", poll=0.3)
                assert command(s, 22, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == 0
            wait_for(lambda: all(heartbeats[s].custom_mode == 0x3040000 for s in (1, 2, 3)),
                     60, "all three holding after takeoff", poll=0.2)  # fmt: skip
            # One formation: the same circle, each about its own origin (north, east, up).
            for s in (1, 2, 3):
                east = (s - 2) * SPACING_M
                r = command(s, 31010, 1, RADIUS_M, OMEGA, DURATION_S, 0.0, east, ALT_M)
                assert r == 0, f"vehicle {s} refused the formation"
            wait_for(lambda: all(reached.get(s, 0) >= 1.0 for s in (1, 2, 3)), 120,
                     "formation flown", poll=0.2)  # fmt: skip
            zenoh_keys = _zenoh_keys(zports)
        finally:
            stop.set()
            t.join(2)
            conn.close()
    assert zenoh_keys == [{"quadsil/1/state"}, {"quadsil/2/state"}, {"quadsil/3/state"}]
    for s in (1, 2, 3):
        pos, ref = (
            track.get((s, "LOCAL_POSITION_NED"), {}),
            track.get((s, "POSITION_TARGET_LOCAL_NED"), {}),
        )
        pairs = [(pos[t], ref[t]) for t in ref if t in pos]  # same autopilot instant
        assert len(pairs) >= 10, f"vehicle {s}: {len(pairs)} paired samples"
        err = max(math.dist((p.x, p.y, p.z), (r.x, r.y, r.z)) for p, r in pairs)
        # on truth a single vehicle tracks a 1 m circle at 0.6 rad/s within a few cm
        assert err < 0.15, f"vehicle {s} tracking error {err:.3f} m"
        # and it flew its own slot: the last references lie on the circle about east (s-2)*3
        last = sorted(pairs, key=lambda pr: pr[1].time_boot_ms)[-5:]
        for _, r in last:
            radius = math.hypot(r.x, r.y - (s - 2) * SPACING_M)  # NED: y is east
            assert radius == pytest.approx(RADIUS_M, abs=0.05), (s, r.x, r.y)
    # Each plant's own log (truth) ends in its own slot, at the formation altitude.
    for i, log in enumerate(logs):
        rows = list(csv.DictReader(log.open()))
        x, y, z = (float(rows[-1][k]) for k in ("x_m", "y_m", "z_m"))  # ENU: x east
        assert math.hypot(x - (i - 1) * SPACING_M, y) < RADIUS_M + 0.3, (i, x, y)
        assert abs(z - ALT_M) < 0.3, (i, z)


def _zenoh_keys(ports: list[int]) -> list[set[str]]:
    """Which state keys each autopilot's own zenoh endpoint serves."""
    import zenoh

    out = []
    for p in ports:
        cfg = zenoh.Config()
        cfg.insert_json5("mode", '"client"')
        cfg.insert_json5("scouting/multicast/enabled", "false")
        cfg.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{p}"]))
        with zenoh.open(cfg) as s:
            keys = set()
            end = time.monotonic() + 5
            while not keys and time.monotonic() < end:
                for reply in s.get("quadsil/*/state", timeout=2.0):
                    if reply.ok is not None:
                        keys.add(str(reply.ok.key_expr))
        out.append(keys)
    return out
