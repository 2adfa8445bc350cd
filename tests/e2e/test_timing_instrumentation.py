"""The autopilot's real-time timing figures against a synthetic clock, through the real
`autopilot.cli.build()` and `Autopilot.on_sensor` (the sensor-driven loop): period error,
sensor-to-actuator latency and deadline misses are exactly what the clock says.
"""

from __future__ import annotations

import json
import types

import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot import cli, loop
from tests.conftest import free_udp_port

pytestmark = pytest.mark.serial  # timing on the wall clock: alone (Makefile)

RATE_HZ = 500.0
PERIOD_S = 1.0 / RATE_HZ


class FakeClock:
    """perf_counter/monotonic that only move when the test says so."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def hil_sensor(time_usec: int):
    # A vehicle at rest, level, FRD: specific force -g on z; a plausible magnetic field.
    return mavlink.MAVLink_hil_sensor_message(
        time_usec, 0.0, 0.0, -9.81, 0.0, 0.0, 0.0, 0.2, 0.0, 0.4, 1013.25, 0.0, 0.0, 20.0,
        0x1FFF, 0,
    )  # fmt: skip


@pytest.fixture
def autopilot_rt(monkeypatch):
    args = cli.parse_args(
        ["--realtime", "--no-zenoh", "--gcs", "none", "--api", "none", "--rate", f"{RATE_HZ:g}",
         "--plant", f"udpout:127.0.0.1:{free_udp_port()}"]
    )  # fmt: skip
    ap, _ = cli.build(args)
    clock = FakeClock()
    monkeypatch.setattr(
        loop, "time", types.SimpleNamespace(perf_counter=clock, monotonic=clock, sleep=None)
    )
    yield ap, clock
    ap.close()


def test_deadline_misses_period_error_and_latency_follow_the_clock(autopilot_rt, capsys):
    ap, clock = autopilot_rt
    # Arrival lateness (s) of each sample after its on-time instant k * period: on time, a
    # little late, then 1.5 periods late (a miss), back on time (early relative to the late
    # one: no miss), and one exactly 0.99 periods late (no miss: within one period).
    late = [0.0, 0.0, 0.0003, 0.0, 1.5 * PERIOD_S, 0.0, 0.0, 0.99 * PERIOD_S, 0.0, 0.0]
    for k, lat in enumerate(late):
        clock.t = 100.0 + k * PERIOD_S + lat
        ap.on_sensor(hil_sensor(k * 2000))
    assert ap.counters.sensors == len(late)
    assert ap.counters.deadline_misses == 1
    t = ap.timing
    assert t.iterations == len(late)  # one control tick per sample at equal rates
    assert t.late_iterations == 1  # LoopTiming agrees: only the 1.5-period gap
    # |period - nominal| per iteration (us): the lateness differences.
    expect = [abs(late[k] - late[k - 1]) * 1e6 for k in range(1, len(late))]
    pe = t.stats["period_error_us"]
    assert pe.count == len(expect)
    assert pe.max == pytest.approx(max(expect), abs=1e-3)
    assert pe.sum == pytest.approx(sum(expect), abs=1e-3)
    assert t.worst_period_error_us == pytest.approx(1.5 * PERIOD_S * 1e6, abs=1e-3)
    # The clock stands still inside an iteration: every latency and compute time is 0.
    s2a = t.stats["sensor_to_actuator_us"]
    assert s2a.count == len(late) and s2a.max == 0.0
    assert t.stats["estimator_us"].count == len(late)
    # The exit report (`autopilot: timing {json}`) carries it all, JSON-safe.
    cli._report_timing(ap, None)
    line = [x for x in capsys.readouterr().out.splitlines() if x.startswith("autopilot: timing ")]
    rep = json.loads(line[-1].removeprefix("autopilot: timing "))
    assert rep["counters"]["deadline_misses"] == 1 and rep["deadline_misses"] == 1
    assert rep["period_error_us"]["n"] == len(expect)
    assert rep["lockstep"] is False


def test_a_silent_gap_is_one_miss_and_lockstep_counts_none(autopilot_rt):
    ap, clock = autopilot_rt
    clock.t = 100.0
    ap.on_sensor(hil_sensor(0))
    clock.t += 0.5  # the plant stalled half a second, then resumes with the next step
    ap.on_sensor(hil_sensor(2000))
    assert ap.counters.deadline_misses == 1
    # A plant that skipped steps on time (its clock says 0.5 s passed too) is not late.
    clock.t += 0.5
    ap.on_sensor(hil_sensor(2000 + 500_000))
    assert ap.counters.deadline_misses == 1
    # Lockstep: wall gaps are not deadlines (the plant waits for us).
    ap.lockstep = True
    clock.t += 5.0
    ap.on_sensor(hil_sensor(2000 + 502_000))
    assert ap.counters.deadline_misses == 1


def test_duplicate_sample_is_answered_without_counting(autopilot_rt):
    ap, clock = autopilot_rt
    clock.t = 100.0
    ap.on_sensor(hil_sensor(0))
    clock.t += 10 * PERIOD_S
    ap.on_sensor(hil_sensor(0))  # re-sent: answered, not fused, no deadline bookkeeping
    assert ap.counters.duplicate_sensors == 1
    assert ap.counters.deadline_misses == 0
    clock.t += PERIOD_S
    ap.on_sensor(hil_sensor(2000))  # 11 periods after the first arrival, 1 of plant time
    assert ap.counters.deadline_misses == 1
