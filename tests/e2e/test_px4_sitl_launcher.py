"""The PX4 launcher as a process (`python -m groundstation.sitl_px4`, what `gs sitl
--autopilot px4` runs): both children in one run folder, ready, and SIGTERM stops both."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from quadsil import supervise
from tests.peers import INSTANCES, require_px4

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(120)]

REPO = Path(__file__).resolve().parents[2]


def test_launcher_starts_both_in_one_folder_and_sigterm_stops_both(tmp_path):
    peers = require_px4()
    run = tmp_path / "run"
    env = supervise.python_env(QUADSIL_PEERS=str(peers))
    p = supervise.spawn(
        [sys.executable, "-m", "groundstation.sitl_px4", "--instance",
         str(INSTANCES["px4_sitl_launcher"]), "--log-dir", str(run)],
        cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    out = []
    try:
        end = time.monotonic() + 60
        for line in p.stdout:
            out.append(line)
            if "Ctrl-C stops both" in line or time.monotonic() > end:
                break
        assert any("PX4 on simplant ready" in x for x in out), "".join(out)
        for f in ("simplant.log", "px4.log", "plant.csv"):
            assert (run / f).exists(), f
        os.kill(p.pid, signal.SIGTERM)
        rest, _ = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            supervise.stop(p, 5.0)
    assert p.returncode == 0, "".join(out) + rest
    assert "stopped: {'px4'" in rest and "'simplant': 0" in rest, rest
    assert "Exiting" in (run / "px4.log").read_text()
    assert "simplant: stats" in (run / "simplant.log").read_text()


def test_launcher_without_px4_names_both_places(tmp_path):
    if (REPO.parent / "shared" / "peers" / "px4").exists():
        pytest.skip("../shared/peers holds PX4 here: it cannot be missing (see the unit test)")
    # wide: rich wraps at the terminal's width, inside a long path too ("nowher e")
    env = supervise.python_env(QUADSIL_PEERS=str(tmp_path / "nowhere"), COLUMNS="1000")
    r = subprocess.run(
        [sys.executable, "-m", "groundstation.sitl_px4", "--log-dir", str(tmp_path / "run")],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    shown = " ".join((r.stdout + r.stderr).split())  # rich wraps long lines
    assert r.returncode == 1
    assert "PX4 SITL not found" in shown and str(tmp_path / "nowhere") in shown
    assert not (tmp_path / "run" / "simplant.log").exists()


def test_simplant_waits_for_a_px4_that_never_connects_and_stops_cleanly():
    from tests.conftest import free_tcp_port

    port = free_tcp_port()
    p = supervise.spawn(
        [sys.executable, "-m", "simplant", "--px4", "--link", f"tcpin:127.0.0.1:{port}"],
        cwd=REPO, env=supervise.python_env(), stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        first = p.stdout.readline()
        assert f"tcpin:127.0.0.1:{port}" in first and "free-run" in first, first
        time.sleep(1.0)  # nobody connects: it waits, neither stepping nor spinning out
        assert p.poll() is None
        os.kill(p.pid, signal.SIGTERM)
        rest, _ = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            supervise.stop(p, 5.0)
    assert p.returncode == 0, rest
    assert "after 0 steps" in rest and '"disconnects": 0' in rest


def test_gs_bench_lockstep_both_autopilots_side_by_side(tmp_path):
    """`gs bench --lockstep --autopilot both`: quadsil's autopilot and PX4 on the same plant in
    one run, each the asked simulated seconds; figures printed (docs/timing.md), bounds
    generous (a busy machine runs either below 1x; 0.05x would be a stall)."""
    import json

    peers = require_px4()
    out = tmp_path / "speed.json"
    env = supervise.python_env(QUADSIL_PEERS=str(peers), COLUMNS="200")
    r = subprocess.run(
        [sys.executable, "-m", "groundstation", "bench", "--lockstep", "--autopilot", "both",
         "--duration", "4", "--instance", str(INSTANCES["px4_sitl_launcher"]), "--json",
         str(out)],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=150,
    )  # fmt: skip
    print(r.stdout)
    assert r.returncode == 0, r.stdout + r.stderr
    rows = json.loads(out.read_text())["rows"]
    assert list(rows) == ["quadsil", "px4"]
    for name, row in rows.items():
        assert row["steps"] == 1000, (name, row)  # 4 s at 250 Hz, every step answered
        assert row["sim_s_per_wall_s"] > 0.05, (name, row)
    assert rows["px4"]["freerun_steps"] > 0 and rows["quadsil"]["freerun_steps"] == 0
    assert "quadsil" in r.stdout and "px4" in r.stdout and "sim s / wall s" in r.stdout


def test_gs_bench_px4_needs_lockstep():
    r = subprocess.run(
        [sys.executable, "-m", "groundstation", "bench", "--autopilot", "px4"],
        cwd=REPO, env=supervise.python_env(COLUMNS="200"), capture_output=True, text=True,
        timeout=60,
    )  # fmt: skip
    assert r.returncode != 0 and "give --lockstep" in r.stdout + r.stderr, r.stdout + r.stderr
