"""`gs sitl --autopilot px4`: the CLI's hook to simplant + PX4 SITL (groundstation.sitl_px4).

Bad choices exit 2 with a reason before anything starts (a missing PX4 is tested on the
launcher itself, tests/e2e/test_px4_sitl_launcher.py: from the repository, ../shared/peers is
always found when it exists); with PX4 present the stack comes up
(PX4 "Ready for takeoff" on simplant's sensors), runs for --duration and leaves nothing behind.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from tests import peers

pytestmark = pytest.mark.e2e


def _gs(*args: str, env: dict | None = None, timeout_s: float = 150.0):
    return subprocess.run(
        [sys.executable, "-m", "groundstation", *args], capture_output=True, text=True,
        timeout=timeout_s, env=env, stdin=subprocess.DEVNULL,
    )  # fmt: skip


def test_unknown_autopilot_is_a_usage_error(tmp_path):
    r = _gs("sitl", "--autopilot", "ardupilot", "--log-dir", str(tmp_path / "run"))
    assert r.returncode == 2, r
    assert "quadsil or px4" in r.stdout + r.stderr
    assert not (tmp_path / "run").exists()  # refused before anything started


def test_px4_on_simplant_comes_up_and_stops(tmp_path):
    d = peers.require_px4()
    env = dict(os.environ, QUADSIL_PEERS=str(d))
    inst = peers.INSTANCES["px4_gs_sitl_cli"]
    r = _gs("--timeout", "120", "sitl", "--autopilot", "px4", "--instance", str(inst),
            "--speed-factor", "max", "--duration", "3", "--log-dir", str(tmp_path / "run"),
            env=env, timeout_s=200.0)  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    assert "PX4 on simplant ready" in r.stdout, r.stdout
    assert "stopped" in r.stdout
    # no px4 of this instance left (its command line carries the instance: -i 9)
    ps = subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout
    assert not [ln for ln in ps.splitlines() if "px4" in ln and f"-i {inst} " in ln], ps
