"""quadsil's own stack (simplant + autopilot) over byte-stream plant links, lockstep:
TCP (simplant `tcpin:`, autopilot `tcp:`) and a serial pair at 921600 baud (two
pseudo-terminals joined by a relay here, as `socat pty,raw pty,raw` would, that cuts every
chunk in two so frames split across reads). The paper's hover scenario for 2 simulated
seconds: every step answered (lockstep holds), nothing malformed; nothing re-sent over TCP
(reliable), only the start-up step over serial (a port flushes its input when opened).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from quadsil import supervise
from tests.conftest import free_tcp_port
from tests.support.ptypair import PtyPair

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(120)]

REPO = Path(__file__).resolve().parents[2]
DURATION_S = 2.0
RATE_HZ = 250.0


def fly(plant_link: str, autopilot_link: str) -> dict:
    env = supervise.python_env()
    plant = supervise.spawn(
        [sys.executable, "-m", "simplant", "--link", plant_link, "--scenario", "hover",
         "--rate", f"{RATE_HZ:g}", "--duration", f"{DURATION_S:g}", "--ideal"],
        cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    time.sleep(0.5)  # the TCP server listens before the autopilot connects (it also retries)
    ap = supervise.spawn(
        [sys.executable, "-m", "autopilot", "--plant", autopilot_link, "--gcs", "none",
         "--api", "none", "--no-zenoh", "--rate", f"{RATE_HZ:g}"],
        cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        out, _ = plant.communicate(timeout=90)
    finally:
        if plant.poll() is None:
            out = supervise.finish(plant, 0.0, signal.SIGKILL)
        ap_out = supervise.finish(ap, 10.0, signal.SIGINT)
    assert plant.returncode == 0, out + ap_out
    line = next(x for x in out.splitlines() if x.startswith("simplant: stats "))
    return json.loads(line[len("simplant: stats ") :])


def check(stats: dict, resends_max: int = 0) -> None:
    steps = round(DURATION_S * RATE_HZ)
    assert stats["steps"] == steps
    assert stats["controls"] == steps  # one answer per step: lockstep over a stream
    assert stats["malformed"] == 0
    assert stats["resends"] <= resends_max
    assert stats["stale_controls"] <= stats["resends"]  # a re-sent step answered twice


def test_plant_link_over_tcp():
    port = free_tcp_port()
    check(fly(f"tcpin:127.0.0.1:{port}", f"tcp:127.0.0.1:{port}"))


def test_plant_link_over_a_serial_pair_at_921600_baud():
    pair = PtyPair()
    try:
        # opening a serial port flushes what was waiting in it: step 0 is re-sent (every
        # lockstep timeout, 0.5 s) until the autopilot is up; after that, none
        check(fly(f"serial:{pair.a_name}:921600", f"serial:{pair.b_name}:921600"), 20)
        assert pair.forwarded > 10_000
    finally:
        pair.close()
