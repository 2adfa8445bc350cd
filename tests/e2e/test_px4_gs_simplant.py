"""`gs` commands fly PX4 on simplant: arm, takeoff, goto, land --wait (each a gs process, as
an operator types them), PX4's estimate and simplant's truth within 0.5 m of each other and
of the target. The stack is the PX4 launcher (`Px4Sitl`, what `gs sitl --autopilot px4`
runs); gs talks to PX4's API link. Between steps a plain pymavlink client reads PX4's state.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from groundstation.sitl_px4 import Px4Sitl, Px4SitlConfig
from tests.e2e.test_px4_simplant import Truth, wrap
from tests.peers import INSTANCES, require_px4
from tests.px4_client import Px4Client, mavlink

pytestmark = [pytest.mark.e2e, pytest.mark.slow, pytest.mark.timeout(300)]

ROOT = Path(__file__).resolve().parents[2]
INSTANCE = INSTANCES["px4_gs_simplant"]
TAKEOFF_M = 2.5
GOTO_NEU = (2.0, 1.0, 2.5)  # gs goto: north, east, up from home
TOL_M = 0.5


def gs(url: str, *args: str) -> str:
    env = dict(os.environ, MAVLINK20="1", COLUMNS="200")
    sysid = str(INSTANCE + 1)  # PX4's instance I is system I + 1
    r = subprocess.run(
        [sys.executable, "-m", "groundstation", "--link", url, "--sysid", sysid, "--timeout",
         "20", *args],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    assert r.returncode == 0, f"gs {' '.join(args)}: exit {r.returncode}\n{r.stdout}\n{r.stderr}"
    return r.stdout


def observe(url: str, pred, timeout_s: float, what: str) -> tuple[float, tuple]:
    """(PX4 time s, PX4's local NED position) once pred(client) holds."""
    c = Px4Client(url)
    try:
        c.wait(lambda: c.sysid and pred(c), timeout_s, what)
        p = c.last["LOCAL_POSITION_NED"]
        return p.time_boot_ms * 1e-3, (p.x, p.y, p.z)
    finally:
        c.close()


def test_gs_arm_takeoff_goto_land_fly_px4_on_simplant(tmp_path):
    peers = require_px4()
    # PX4 disarms 10 s (simulated) after an arming without take-off: two gs processes can
    # take longer than that to start on a busy machine (lockstep runs ~1.2x real time)
    cfg = Px4SitlConfig(instance=INSTANCE, log_dir=tmp_path, peers=peers, speed_factor="max",
                        seed=3, params={"COM_DISARM_PRFLT": "60"})  # fmt: skip
    url = cfg.api_url
    target = (GOTO_NEU[0], GOTO_NEU[1], -GOTO_NEU[2])
    with Px4Sitl(cfg) as sitl:
        sitl.wait_ready(60.0)
        gs(url, "arm", "--wait", "60")
        gs(url, "takeoff", str(TAKEOFF_M), "--wait")
        gs(url, "goto", *(str(v) for v in GOTO_NEU))

        def near(c):
            p = c.ned()
            return p is not None and math.dist(p, target) < 0.3

        t_goto, est_goto = observe(url, near, 60, f"PX4 within 0.3 m of {target}")
        gs(url, "land", "--wait")
        t_land, est_land = observe(url, lambda c: c.last.get("HEARTBEAT") and not c.armed, 30,
                                   "disarmed")  # fmt: skip
    truth = Truth(tmp_path / "plant.csv")
    for name, t, est, want in (("goto", t_goto, est_goto, target),
                               ("land", t_land, est_land, (*target[:2], 0.0))):  # fmt: skip
        tr = Truth.ned(truth.at(t))
        print(f"gs {name}: PX4 {tuple(round(v, 2) for v in est)}, simplant "
              f"{tuple(round(v, 2) for v in tr)}, target {want}")  # fmt: skip
        assert math.dist(est, tr) < TOL_M and math.dist(tr, want) < TOL_M
    assert truth.at(t_land)["z_m"] == 0.0


def test_px4_flies_simplant_in_real_time(tmp_path):
    """simplant --realtime serving PX4 (its clock follows the plant's, which follows the wall):
    arm, take off, hold, land, disarm; EKF2 against simplant's truth over the flight. Waits
    are wall-clock but generous (a real-time flight cannot run faster than 1x: ~25 s of it);
    on a machine too busy to keep 250 Hz (the plant's late/zero-input steps, printed) PX4
    flies on stale motor commands, which this test is meant to catch."""
    peers = require_px4()
    cfg = Px4SitlConfig(instance=INSTANCE, log_dir=tmp_path, peers=peers, lockstep=False, seed=4)
    pos: list = []
    att: list = []
    with Px4Sitl(cfg) as sitl:
        sitl.wait_ready(60.0)
        c = Px4Client(cfg.api_url)

        def keep(msg):
            if msg.get_type() == "LOCAL_POSITION_NED":
                pos.append((msg.time_boot_ms * 1e-3, (msg.x, msg.y, msg.z)))
            elif msg.get_type() == "ATTITUDE":
                att.append((msg.time_boot_ms * 1e-3, (msg.roll, msg.pitch, msg.yaw)))

        c.on_message = keep
        try:
            c.wait(lambda: c.sysid and pos, 20, "PX4's heartbeat and position on its API link")
            c.wait(lambda: c.acks.get(mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == 0, 30,
                   "arming in TAKEOFF", every=lambda: (c.set_mode("TAKEOFF"), c.arm()),
                   every_s=2.0)  # fmt: skip
            c.wait(lambda: c.mode_is("TAKEOFF"), 20, "PX4 in TAKEOFF")
            c.wait(lambda: c.mode_is("LOITER"), 40, "take-off done (PX4 switches to Hold)")
            t_up = pos[-1][0]
            c.wait(lambda: pos[-1][0] > t_up + 3.0, 20, "3 s hold after take-off")
            held = pos[-1]
            c.set_mode("LAND")
            c.wait(lambda: not c.armed, 60, "landing and auto-disarm")
            landed = pos[-1]
        finally:
            c.close()
    stats = json.loads((tmp_path / "simplant.log").read_text().rsplit("simplant: stats ", 1)[1]
                       .splitlines()[0])  # fmt: skip
    truth = Truth(tmp_path / "plant.csv")
    pos_err = [math.dist(e, Truth.ned(r)) for t, e in pos if (r := truth.at(t)) is not None]
    att_err = [max(abs(wrap(a - b)) for a, b in zip(e, Truth.euler_ned(r), strict=True))
               for t, e in att if (r := truth.at(t)) is not None]  # fmt: skip
    rms = lambda v: math.sqrt(sum(x * x for x in v) / len(v))  # noqa: E731
    held_truth, landed_truth = Truth.ned(truth.at(held[0])), Truth.ned(truth.at(landed[0]))
    print(f"real time: {stats['steps']} steps, {stats['late_steps']} late, "
          f"{stats.get('zero_input_steps', 0)} zero-input, {stats['stale_controls']} stale; "
          f"held PX4 {tuple(round(v, 2) for v in held[1])} truth "
          f"{tuple(round(v, 2) for v in held_truth)}; landed PX4 "
          f"{tuple(round(v, 2) for v in landed[1])} truth "
          f"{tuple(round(v, 2) for v in landed_truth)}; EKF2 vs truth position RMS "
          f"{rms(pos_err):.3f} m max {max(pos_err):.3f} m ({len(pos_err)}), attitude RMS "
          f"{math.degrees(rms(att_err)):.2f} deg max {math.degrees(max(att_err)):.2f} deg")
    assert len(pos_err) > 100 and len(att_err) > 100
    assert math.dist(held[1], held_truth) < TOL_M and math.dist(held_truth, (0, 0, -2.5)) < TOL_M
    assert math.dist(landed_truth[:2], (0, 0)) < TOL_M and truth.at(landed[0])["z_m"] == 0.0
    assert rms(pos_err) < 0.35 and math.degrees(max(att_err)) < 5.0
