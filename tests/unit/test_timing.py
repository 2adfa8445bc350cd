"""autopilot.timing: bins, percentiles against exact nearest-rank values, rolling window,
loop accounting against a synthetic clock."""

from __future__ import annotations

import math
import random
import time

import pytest

from autopilot.telemetry_schema import TOPIC_FIELDS
from autopilot.timing import (
    FIGURES,
    LINEAR_US,
    N_BINS,
    LoopTiming,
    TimingStat,
    bin_edges,
    bin_index,
    percentiles_from_counts,
)


def exact_percentile(values: list[float], q: float) -> float:
    xs = sorted(values)
    return xs[max(1, math.ceil(len(xs) * q / 100.0 - 1e-9)) - 1]


def tolerance_us(v: float) -> float:
    """Half a bin: 0.5 us in the linear range, 1/128 of the value above it."""
    return 0.5 + 1e-9 if v < LINEAR_US else v / 128.0 + 1e-9


def test_bins_cover_values_and_have_the_stated_resolution():
    rng = random.Random(1)
    values = [rng.uniform(0, 300) for _ in range(2000)]
    values += [math.exp(rng.uniform(0, math.log(6e7))) for _ in range(2000)]
    values += [0.0, 127.999, 128.0, 255.999, 256.0, 2.0**26, 2.0**27 - 1]
    for v in values:
        i = bin_index(v)
        lo, hi = bin_edges(i)
        assert 0 <= i < N_BINS
        assert lo <= v < hi, (v, i, lo, hi)
        assert hi - lo <= max(1.0, lo / 64.0) + 1e-9
    # bins tile the axis without gaps or overlaps
    for i in range(N_BINS - 1):
        assert bin_edges(i)[1] == pytest.approx(bin_edges(i + 1)[0], rel=1e-12)
    # out of range and garbage do not raise
    assert bin_index(-5.0) == 0
    assert bin_index(math.nan) == 0
    assert bin_index(1e12) == N_BINS - 1


@pytest.mark.parametrize("dist", ["uniform", "exponential", "bimodal"])
def test_percentiles_match_exact_nearest_rank_within_half_a_bin(dist):
    rng = random.Random(7)
    if dist == "uniform":
        values = [rng.uniform(0.0, 2000.0) for _ in range(20000)]
    elif dist == "exponential":
        values = [rng.expovariate(1 / 80.0) for _ in range(20000)]
    else:  # mostly fast, a few slow iterations: the tail must show in p99.9
        values = [rng.gauss(60.0, 5.0) for _ in range(19960)]
        values += [rng.uniform(4000.0, 5000.0) for _ in range(40)]
        rng.shuffle(values)
    stat = TimingStat(window=len(values))
    for v in values:
        stat.add(v)
    qs = (50.0, 90.0, 99.0, 99.9, 100.0)
    got = stat.percentiles(qs)
    for q, g in zip(qs, got, strict=True):
        want = exact_percentile(values, q)
        assert g == pytest.approx(want, abs=tolerance_us(want)), (q, want, g)
    # rolling window spans the whole run here: same answer up to the exact-min/max clamp
    for g, r in zip(got[:-1], stat.percentiles(qs[:-1], rolling=True), strict=True):
        assert r == pytest.approx(g, abs=tolerance_us(g))
    s = stat.run_summary()
    assert s["n"] == len(values)
    assert s["max"] == max(values) and s["min"] == min(values)
    assert s["mean"] == pytest.approx(sum(values) / len(values), rel=1e-9)
    if dist == "bimodal":
        assert s["p999"] > 3900.0  # the slow 0.2 % is visible ...
        assert s["p99"] < 100.0  # ... and does not pollute p99


def test_rolling_window_forgets_old_samples_run_histogram_does_not():
    stat = TimingStat(window=100)
    for _ in range(100):
        stat.add(1000.0)
    for _ in range(100):
        stat.add(10.0)
    roll = stat.rolling_summary()
    assert roll["n"] == 100
    assert roll["p50"] == pytest.approx(10.5) and roll["max"] == pytest.approx(10.5)
    run = stat.run_summary()
    assert run["n"] == 200 and run["max"] == 1000.0
    assert run["p99"] == pytest.approx(1000.0, rel=1 / 128)
    # partially refreshed window: 30 new samples of 500 us among 70 of 10 us
    for _ in range(30):
        stat.add(500.0)
    assert stat.percentiles((50.0, 69.0, 71.0), rolling=True) == pytest.approx(
        [10.5, 10.5, 500.0], rel=1 / 128
    )
    assert sum(stat.roll_counts) == 100 and sum(stat.roll_groups) == 100
    assert sum(stat.counts) == 230


def test_empty_and_single_sample():
    stat = TimingStat(window=10)
    assert all(math.isnan(v) for v in stat.percentiles())
    assert math.isnan(stat.run_summary()["max"])
    stat.add(1234.0)
    assert stat.percentiles((0.0, 50.0, 100.0)) == [1234.0, 1234.0, 1234.0]  # exact clamp
    assert stat.histogram() == [(*bin_edges(bin_index(1234.0)), 1)]
    with pytest.raises(ValueError):
        TimingStat(window=0)


def test_percentiles_from_plain_counts_need_no_groups():
    counts = [0] * N_BINS
    counts[5] = 10
    counts[bin_index(3000.0)] = 10
    p25, p75 = percentiles_from_counts(counts, (25.0, 75.0))
    assert p25 == 5.5 and p75 == pytest.approx(3000.0, rel=1 / 128)


def test_loop_timing_against_a_synthetic_clock():
    rate = 500.0
    lt = LoopTiming(rate, window=1000)
    period = 1.0 / rate
    t = 100.0
    errors_us = []
    assert lt.tick(t) == 0.0  # the first tick has no period
    # alternate 50 us late / 50 us early, then one iteration a whole period late (late),
    # one 1.9 ms late (not late: within one period), one on time
    pattern = [50.0, -50.0] * 200 + [2500.0, 1900.0, 0.0]
    for e in pattern:
        t += period + e * 1e-6
        errors_us.append(lt.tick(t))
    assert errors_us == pytest.approx(pattern, abs=1e-3)  # float clock at t ~ 100 s
    assert lt.late_iterations == 1
    assert lt.iterations == len(pattern) + 1
    assert lt.worst_period_error_us == pytest.approx(2500.0, abs=1e-3)
    stat = lt.stats["period_error_us"]
    assert stat.count == len(pattern)
    p50, p99 = stat.percentiles((50.0, 99.0))
    assert p50 == pytest.approx(50.0, abs=0.5)  # |error| is histogrammed
    assert p99 == pytest.approx(50.0, abs=0.5)
    assert stat.max == pytest.approx(2500.0, abs=1e-3)
    # a pause must not count as a period once the loop says so
    lt.restart()
    assert lt.tick(t + 10.0) == 0.0
    assert lt.late_iterations == 1
    # other figures
    for v in (100.0, 200.0, 300.0):
        lt.add("controller_us", v)
    assert lt.stats["controller_us"].run_summary()["p50"] == pytest.approx(200.0, rel=1 / 128)
    with pytest.raises(KeyError):
        lt.add("no_such_figure", 1.0)


def test_payload_and_report_shapes():
    lt = LoopTiming(1000.0)
    for k in range(50):
        lt.tick(k * 1e-3)
        for f in FIGURES[1:]:
            lt.add(f, 10.0 + k)
    p = lt.payload()
    documented = set(TOPIC_FIELDS["timing"]) - {"telemetry_dropped"}  # the tap adds it
    assert set(p) == documented
    for f in FIGURES:
        assert set(p[f]) == {"n", "p50", "p90", "p99", "p999", "max"}
    assert p["sensor_to_actuator_us"]["n"] == 50
    assert p["window"] == 1000 and p["rate_hz"] == 1000.0
    r = lt.report()
    for f in FIGURES:
        assert {"p50", "p99", "p999", "max"} <= set(r[f])
    assert r["controller_us"]["max"] == 59.0
    assert r["deadline_misses"] == 0 and r["rate_hz"] == 1000.0


def test_add_is_constant_time_and_cheap():
    """O(1) per sample: cost independent of the window and of the samples so far."""

    def cost_us(window: int, n: int = 20000) -> float:
        stat = TimingStat(window=window)
        rng = random.Random(3)
        values = [rng.expovariate(1 / 100.0) for _ in range(n)]
        # CPU time of this thread: a busy machine delays the test, not the work it measures
        t0 = time.thread_time()
        for v in values:
            stat.add(v)
        return (time.thread_time() - t0) / n * 1e6

    small, large = min(cost_us(10) for _ in range(3)), min(cost_us(100000) for _ in range(3))
    assert small < 10.0 and large < 10.0  # ~0.7 us measured; 10 us = broken, not noise
    assert large < 3.0 * small + 1.0


def test_add_bins_every_value_as_bin_index_does():
    """TimingStat.add has bin_index written in: the same bin for every kind of value."""
    import random

    from autopilot.timing import N_BINS, TimingStat, bin_index

    rnd = random.Random(3)
    values = [0.0, -0.0, -5.0, float("nan"), 0.5, 127.999, 128.0, 128.0001, 1e300,
              2.0**26, 2.0**27, *(rnd.uniform(0, 3e8) for _ in range(2000)),
              *(rnd.expovariate(0.01) for _ in range(2000))]  # fmt: skip
    for v in values:
        st = TimingStat(window=4)
        st.add(v)
        assert st.counts.index(1) == bin_index(v) < N_BINS, v
