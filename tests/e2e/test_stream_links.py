"""quadsil's own stack (simplant + autopilot) over byte-stream plant links, lockstep:
TCP (simplant `tcpin:`, autopilot `tcp:`) and a serial pair at 921600 baud (two
pseudo-terminals joined by a relay here, as `socat pty,raw pty,raw` would, that cuts every
chunk in two so frames split across reads). The paper's hover scenario for 2 simulated
seconds: every step answered (lockstep holds), nothing malformed; nothing re-sent over TCP
(reliable), only the start-up step over serial (a port flushes its input when opened).
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import threading
import time
import tty
from pathlib import Path

import pytest

from quadsil import supervise
from tests.conftest import free_tcp_port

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


class PtyPair:
    """Two pseudo-terminals joined back to back (what socat's pty,raw pty,raw gives): bytes
    written to one slave come out of the other. Each chunk is forwarded in two writes, so
    frames split across reads on both sides."""

    def __init__(self) -> None:
        self.a_master, a_slave = os.openpty()
        self.b_master, b_slave = os.openpty()
        for fd in (a_slave, b_slave):
            tty.setraw(fd)
        self.a_name, self.b_name = os.ttyname(a_slave), os.ttyname(b_slave)
        self._slaves = (a_slave, b_slave)  # kept open so the masters never see EOF
        self.forwarded = 0
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        peer = {self.a_master: self.b_master, self.b_master: self.a_master}
        while not self._stop:
            r, _, _ = select.select(list(peer), [], [], 0.1)
            for fd in r:
                try:
                    data = os.read(fd, 4096)
                except OSError:
                    continue
                half = max(1, len(data) // 2)
                for part in (data[:half], data[half:]):
                    if part:
                        os.write(peer[fd], part)
                self.forwarded += len(data)

    def close(self) -> None:
        self._stop = True
        self._thread.join(2)
        for fd in (self.a_master, self.b_master, *self._slaves):
            os.close(fd)


def test_plant_link_over_a_serial_pair_at_921600_baud():
    pair = PtyPair()
    try:
        # opening a serial port flushes what was waiting in it: step 0 is re-sent (every
        # lockstep timeout, 0.5 s) until the autopilot is up; after that, none
        check(fly(f"serial:{pair.a_name}:921600", f"serial:{pair.b_name}:921600"), 20)
        assert pair.forwarded > 10_000
    finally:
        pair.close()
