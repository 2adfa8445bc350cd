"""`gs` commands fly PX4 on simplant: arm, takeoff, goto, land --wait (each a gs process, as
an operator types them), PX4's estimate and simplant's truth within 0.5 m of each other and
of the target. The stack is the PX4 launcher (`Px4Sitl`, what `gs sitl --autopilot px4`
runs); gs talks to PX4's API link. Between steps a plain pymavlink client reads PX4's state.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from groundstation.sitl_px4 import Px4Sitl, Px4SitlConfig
from tests.e2e.test_px4_simplant import Truth
from tests.peers import INSTANCES, require_px4
from tests.px4_client import Px4Client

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
