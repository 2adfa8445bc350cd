"""`gs bench` as a user runs it (a process, the real simplant + autopilot under it): a short
real-time run at 500 Hz with no iteration later than a generous bound and the report (JSON,
text, PNG) complete; a lockstep run reporting the speed factor; a short soak whose report is
complete and sane.

The bound (50 ms, 25 periods) catches an order-of-magnitude regression (a blocking call in the
loop, a lost wake-up, a 5 ms GIL stall per iteration), not the noise of a shared machine. The
loops run pinned and at SCHED_FIFO where allowed, as docs/timing.md recommends (gs bench's
default).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from groundstation.bench import FIGURES
from tests.support.procs import Proc

pytestmark = [pytest.mark.serial, pytest.mark.timeout(150)]

BOUND_US = 50_000.0
RATE_HZ = 500.0
STATS = ("n", "mean", "min", "p50", "p90", "p99", "p999", "max")
PNG = b"\x89PNG\r\n\x1a\n"


def gs_bench(path: Path, *args: str, timeout_s: float = 100.0) -> tuple[dict, str]:
    """Run `gs bench ... --json path` to its end; (the JSON it wrote, its output)."""
    gs = Proc(["groundstation", "bench", *args, "--json", str(path)], "gs")
    try:
        rc = gs.p.wait(timeout_s)
    finally:
        gs.stop()  # SIGINT: gs stops its children before it exits
    assert rc == 0, gs.output
    return json.loads(path.read_text()), gs.output


def test_realtime_500hz_no_iteration_late_and_report_complete(tmp_path):
    duration = 3.0  # over two phases (hover, trajectory), each a fresh pair of processes
    path = tmp_path / "bench.json"
    rep, output = gs_bench(path, "--rate", f"{RATE_HZ:g}", "--duration", f"{duration:g}")
    assert "target period_error_us.p99" in output  # the text report is printed too
    for f in (*FIGURES, "round_trip_us"):
        want = [k for k in STATS if k != "min"] if f == "round_trip_us" else STATS  # plant: no min
        assert all(k in rep[f] for k in want), (f, rep[f])
        s = rep[f]
        assert s["p50"] <= s["p90"] <= s["p99"] <= s["p999"] <= s["max"], (f, s)
    for k in ("deadline_misses", "rate_hz", "duration_s", "cpu", "load_average_before"):
        assert k in rep
    assert rep["rate_hz"] == RATE_HZ and rep["mode"] == "realtime"
    assert rep["command"].startswith("gs ") and "bench" in rep["command"]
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
    # The generous bound: no iteration of ours later than 50 ms. A stall of the machine's
    # (CI saw one of 455 ms, every other iteration within 1 ms) hits the floor probe beside
    # the loop too, and is attributed to the machine (groundstation.bench.floor.attribute);
    # one the probe did not see is ours and fails here. The bulk stays far below the bound.
    late = [ev for ev in rep["late_events"] if ev["error_us"] >= BOUND_US]
    ours = [ev for ev in late if ev["verdict"] == "ours"]
    assert not ours, (ours, rep["floor"]["probe_period_error_us"])
    if not late:
        assert rep["period_error_us"]["max"] < BOUND_US, rep["period_error_us"]
    assert rep["period_error_us"]["p99"] < BOUND_US / 10, rep["period_error_us"]
    assert rep["sensor_to_actuator_us"]["p99"] < BOUND_US / 10, rep["sensor_to_actuator_us"]
    # The text report and the histogram PNG.
    text = path.with_suffix(".txt").read_text()
    for f in (*FIGURES, "round_trip_us", "deadline misses", "CPU", "load average"):
        assert f in text, f
    png = path.with_suffix(".png").read_bytes()
    assert png[:8] == PNG and len(png) > 10_000


def test_lockstep_reports_the_speed_factor(tmp_path):
    rep, _ = gs_bench(
        tmp_path / "lockstep.json", "--lockstep", "--duration", "2", "--phases", "hover"
    )
    assert rep["mode"] == "lockstep"
    assert rep["sim_s"] == pytest.approx(2.0, abs=1.0 / RATE_HZ)
    # Lockstep on a loaded 2-core machine: well above real time (target 10x on an idle one).
    assert rep["speed_factor"] > 1.0, rep
    assert rep["period_error_us"]["max"] < 1.0  # in plant time every step is exactly 2 ms
    assert rep["deadline_misses"] == 0


def test_short_soak_report_is_complete_and_sane(tmp_path):
    duration, every, warmup = 9.0, 1.5, 3.0
    path = tmp_path / "soak.json"
    args = ("--soak", "--duration", f"{duration:g}", "--sample-every", f"{every:g}")
    rep, output = gs_bench(path, *args, "--warmup", f"{warmup:g}")
    assert "memory flat" in output and rep["mode"] == "soak"
    # One sample every 1.5 s from 0 to 9 s; each with both processes' RSS (a Python process
    # with numpy, pymavlink and zenoh loaded is tens of MB, far below a GB).
    assert len(rep["samples"]) == int(duration / every) + 1
    assert rep["samples"][-1]["t_s"] == pytest.approx(duration, abs=1.0)
    for s in rep["samples"]:
        for proc in ("simplant", "autopilot"):
            assert 10_000 < s["rss_kb"][proc] < 1_000_000, s
    # The rolling timing arrived: a p99 in the samples after the first second, and one
    # non-overlapping 1 s window per second after the warm-up, pooled into the bin.
    assert all(s["period_error_p99_us"] is not None for s in rep["samples"][1:])
    (m,) = rep["minutes"]  # 6 s after the warm-up: one bin
    assert (m["t_start_s"], m["t_end_s"]) == (pytest.approx(warmup), pytest.approx(duration, 1.0))
    assert 0.6 * (duration - warmup) <= m["windows"] <= duration - warmup + 1
    assert 0.0 < m["period_error_p99_us"] <= m["period_error_max_us"] < BOUND_US
    for proc in ("simplant", "autopilot"):
        r = rep["rss"][proc]
        assert r["start_t_s"] >= warmup and r["samples"] == len(rep["samples"]) - 2
        assert r["end_kb"] - r["start_kb"] == r["growth_kb"]
    # It flew: armed and took off over MAVLink without an error, the controller ran.
    assert rep["flight_errors"] == []
    run = rep["run"]
    assert run["controller_us"]["n"] > 0.3 * run["sensor_samples"], run["controller_us"]
    assert run["period_error_us"]["max"] < BOUND_US
    for k in ("memory_flat", "no_deadline_drift", "p99_first_us", "memory_bound"):
        assert k in rep["verdict"]
    png = path.with_suffix(".png").read_bytes()
    assert png[:8] == PNG and len(png) > 10_000
    assert "RSS autopilot" in path.with_suffix(".txt").read_text()
