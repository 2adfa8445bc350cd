"""`gs bench` tells our stalls from the machine's: a known 5 ms stall injected into the
autopilot alone is reported as "ours"; the same stall given to the autopilot and to the probe
at once (what a hypervisor or another task does to every program) as "the machine's".

The stall is a SIGSTOP/SIGCONT of the process: its loop thread cannot run for 5 ms, as in a
garbage collection or a blocking write. Pinned + SCHED_FIFO where permitted (as `gs bench`
by default), so the rest of a busy machine cannot add stalls of its own to the probe.
"""

from __future__ import annotations

import os
import signal
import tempfile
import time
from pathlib import Path

import pytest

from groundstation import bench

pytestmark = pytest.mark.e2e

STALL_S = 0.005


def _stall(pids: list[int]) -> None:
    for p in pids:
        os.kill(p, signal.SIGSTOP)
    end = time.perf_counter() + STALL_S
    while time.perf_counter() < end:  # a sleep could overshoot on a busy machine
        pass
    for p in pids:
        os.kill(p, signal.SIGCONT)


def _run(hook) -> dict:
    cfg = bench.BenchConfig(rate_hz=250.0, duration_s=4.0, phases=("hover",),
                            window_hook=hook, **bench.recommended_sched())  # fmt: skip
    with tempfile.TemporaryDirectory() as d:
        phase = bench.run_phase("hover", cfg, 4.0, Path(d))
    return bench.build_report(cfg, [phase], os.getloadavg(), "test")


def test_a_stall_of_the_autopilot_alone_is_ours() -> None:
    rep = _run(lambda pids: _stall([pids["autopilot"]]))
    ours = rep["period_error_us"]["max"]
    probe = rep["floor"]["probe_period_error_us"]["max"]
    assert ours >= 0.8 * STALL_S * 1e6, f"the stall was not seen: max {ours} us"
    assert rep["verdicts"]["max"]["verdict"] == "ours", rep["verdicts"]
    assert probe < ours, (probe, ours)
    assert rep["floor"]["probe_period_error_us"]["n"] > 0.8 * 250 * 4.0 - 1


def test_the_same_stall_seen_by_the_probe_is_the_machines() -> None:
    rep = _run(lambda pids: _stall([pids["autopilot"], pids["probe_receiver"]]))
    probe = rep["floor"]["probe_period_error_us"]["max"]
    assert probe >= 0.8 * STALL_S * 1e6, f"the probe did not see the stall: {probe} us"
    assert rep["verdicts"]["max"]["verdict"] == "the machine's", rep["verdicts"]
    text = bench.text_report(rep)
    assert "verdict period error max" in text and "the machine's floor" in text
