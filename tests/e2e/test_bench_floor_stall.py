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

pytestmark = [pytest.mark.serial, pytest.mark.e2e]

STALL_S = 0.005
RATE_HZ = 500.0
# A stall of S seconds makes the next arrival late by between S - one period and S, by its
# phase against the stream (a stall starting just after a sample costs S - dt): 3-5 ms here.
SEEN_S = STALL_S - 1.0 / RATE_HZ - 0.0005


def _stall(pids: list[int], at: list[float]) -> None:
    at.append(time.perf_counter())  # CLOCK_MONOTONIC, the clock of the late events
    for p in pids:
        os.kill(p, signal.SIGSTOP)
    end = time.perf_counter() + STALL_S
    while time.perf_counter() < end:  # a sleep could overshoot on a busy machine
        pass
    # The probe's receiver shares the autopilot's CPU and priority: continue it first, so
    # that it does not also wait behind the autopilot's catch-up (which would be ours).
    for p in reversed(pids):
        os.kill(p, signal.SIGCONT)


def _run(targets: tuple[str, ...]) -> tuple[dict, dict]:
    """A 4 s hover window at 500 Hz with the stall in its middle; (report, the late
    iteration of ours that the stall caused, with its verdict)."""
    at: list[float] = []
    cfg = bench.BenchConfig(rate_hz=RATE_HZ, duration_s=4.0, phases=("hover",),
                            window_hook=lambda pids: _stall([pids[t] for t in targets], at),
                            **bench.recommended_sched())  # fmt: skip
    with tempfile.TemporaryDirectory() as d:
        phase = bench.run_phase("hover", cfg, 4.0, Path(d))
    rep = bench.build_report(cfg, [phase], os.getloadavg(), "test")
    # The stalled process reads the datagram that waited for it just after SIGCONT.
    near = [
        ev
        for ev in rep["late_events"]
        if at[0] <= ev["t_s"] <= at[0] + STALL_S + 0.2 and ev["error_us"] >= 1e6 * SEEN_S
    ]
    late = rep["late_events"]
    assert near, f"no late iteration of >= {SEEN_S * 1e3:.1f} ms after the stall: {late}"
    return rep, max(near, key=lambda ev: ev["error_us"])


def test_a_stall_of_the_autopilot_alone_is_ours() -> None:
    rep, ev = _run(("autopilot",))
    assert ev["verdict"] == "ours", ev
    assert rep["verdicts"]["misses"]["ours"] >= 1
    assert rep["floor"]["probe_period_error_us"]["n"] > 0.8 * RATE_HZ * 4.0 - 1


def test_the_same_stall_seen_by_the_probe_is_the_machines() -> None:
    rep, ev = _run(("autopilot", "probe_receiver"))
    assert ev["verdict"] == "the machine's", ev
    probe = rep["floor"]["probe_period_error_us"]["max"]
    assert probe >= SEEN_S * 1e6, f"the probe did not see the stall: {probe} us"
    text = bench.text_report(rep)
    assert "verdict period error max" in text and "the machine's floor" in text
