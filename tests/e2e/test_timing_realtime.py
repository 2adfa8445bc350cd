"""A short real-time run of the real processes at 500 Hz through the benchmark itself: no
iteration later than a generous bound, and the report (JSON, text, PNG) produced and complete.

The bound (50 ms, 25 periods) catches an order-of-magnitude regression (a blocking call in the
loop, a lost wake-up, a 5 ms GIL stall per iteration), not the noise of a shared machine. The
loops run pinned and at SCHED_FIFO where allowed, as docs/timing.md recommends.
"""

from __future__ import annotations

import json

import pytest

from bench.bench_realtime import FIGURES, BenchConfig, recommended_sched, run_bench

pytestmark = pytest.mark.timeout(120)

BOUND_US = 50_000.0
RATE_HZ = 500.0
STATS = ("n", "mean", "min", "p50", "p90", "p99", "p999", "max")


def test_realtime_500hz_no_iteration_late_and_report_complete(tmp_path):
    duration = 3.0  # over two phases (hover, trajectory), each a fresh pair of processes
    cfg = BenchConfig(rate_hz=RATE_HZ, duration_s=duration, **recommended_sched())
    path = tmp_path / "bench.json"
    rep = run_bench(cfg, path, "test")
    on_disk = json.loads(path.read_text())
    assert on_disk == json.loads(json.dumps(rep))  # what was written is what was returned
    for f in (*FIGURES, "round_trip_us"):
        want = [k for k in STATS if k != "min"] if f == "round_trip_us" else STATS  # plant: no min
        assert all(k in rep[f] for k in want), (f, rep[f])
        s = rep[f]
        assert s["p50"] <= s["p90"] <= s["p99"] <= s["p999"] <= s["max"], (f, s)
    for k in ("deadline_misses", "rate_hz", "duration_s", "cpu", "load_average_before"):
        assert k in rep
    assert rep["rate_hz"] == RATE_HZ and rep["mode"] == "realtime"
    assert set(rep["phases"]) == {"hover", "trajectory"}
    # Every sample answered and timed: at 500 Hz for ~duration s, minus start and stop.
    n = rep["sensor_to_actuator_us"]["n"]
    assert 0.8 * RATE_HZ * duration <= n <= RATE_HZ * (duration + 4.0), n
    assert rep["round_trip_us"]["n"] >= 0.8 * RATE_HZ * duration
    assert rep["plant_zero_input_steps"] <= 0.05 * rep["plant_steps"]  # the loop answered
    # The loops really ran: each process used some CPU, neither more than one core.
    for proc in ("simplant", "autopilot"):
        pct = rep["cpu"][proc]["percent_of_one_core"]
        assert 1.0 < pct < 105.0, (proc, pct)
    # The generous bound: no iteration later than 50 ms, no answer slower than 50 ms.
    assert rep["period_error_us"]["max"] < BOUND_US, rep["period_error_us"]
    assert rep["sensor_to_actuator_us"]["max"] < BOUND_US, rep["sensor_to_actuator_us"]
    assert rep["worst_period_error_us"] < BOUND_US
    # The text report and the histogram PNG.
    text = path.with_suffix(".txt").read_text()
    for f in (*FIGURES, "round_trip_us", "deadline misses", "CPU", "load average"):
        assert f in text, f
    png = path.with_suffix(".png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_lockstep_reports_the_speed_factor(tmp_path):
    cfg = BenchConfig(rate_hz=RATE_HZ, duration_s=2.0, lockstep=True, phases=("hover",))
    rep = run_bench(cfg, tmp_path / "lockstep.json", "test")
    assert rep["mode"] == "lockstep"
    assert rep["sim_s"] == pytest.approx(2.0, abs=1.0 / RATE_HZ)
    # Lockstep on a loaded 2-core machine: well above real time (target 10x on an idle one).
    assert rep["speed_factor"] > 1.0, rep
    assert rep["period_error_us"]["max"] < 1.0  # in plant time every step is exactly 2 ms
    assert rep["deadline_misses"] == 0
