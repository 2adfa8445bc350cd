"""`gs bench`'s pure parts: percentiles from the autopilot's documented histogram format, the
soak's pooled per-minute quantile, RSS slope and verdict, and the architecture rule (the
ground station reads what the processes write, it never imports them)."""

from __future__ import annotations

import math
import random
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from groundstation import bench as b

ROOT = Path(__file__).resolve().parents[2]


def nearest_rank(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s), max(1, math.ceil(len(s) * q / 100.0 - 1e-9))) - 1]


def one_us_histogram(values: list[int]) -> list[list[float]]:
    """1 us bins [v, v + 1) (the autopilot's bins below 128 us), as its JSON has them."""
    return [[float(v), float(v + 1), values.count(v)] for v in sorted(set(values))]


@pytest.mark.parametrize("n", [1, 2, 3, 10, 999, 1000, 1001])
def test_histogram_percentiles_are_the_nearest_rank_bins(n):
    rng = random.Random(n)
    values = [rng.randrange(0, 128) for _ in range(n)]
    qs = (50.0, 90.0, 99.0, 99.9, 100.0)
    got = b.histogram_percentiles(one_us_histogram(values), qs)
    # The bin of the nearest-rank sample, reported as the bin's midpoint (v + 0.5).
    assert got == [nearest_rank(values, q) + 0.5 for q in qs]
    # Clamped to the exact extremes when they are known.
    lo, hi = min(values), max(values)
    clamped = b.histogram_percentiles(one_us_histogram(values), qs, lo, hi)
    assert clamped == [min(max(nearest_rank(values, q) + 0.5, lo), hi) for q in qs]


def test_merged_histograms_give_what_one_run_would_have():
    rng = random.Random(7)
    a = [rng.randrange(0, 40) for _ in range(700)]
    c = [rng.randrange(30, 128) for _ in range(300)]
    merged = b.merge_histograms([one_us_histogram(a), one_us_histogram(c)])
    assert merged == [tuple(x) for x in one_us_histogram(a + c)]
    for q in (50.0, 90.0, 99.0, 99.9):
        assert b.histogram_percentiles(merged, [q]) == [nearest_rank(a + c, q) + 0.5]


def test_empty_histogram_is_nan():
    assert all(math.isnan(v) for v in b.histogram_percentiles([], (50.0, 99.0)))
    assert b.merge_figure([([], {"n": 0})]) == {"n": 0}


def test_agrees_with_the_autopilots_own_percentiles_on_its_log_bins():
    """The format is the contract; this pins that reading it back gives the autopilot's own
    figures exactly (log bins above 128 us too). Only the test imports the autopilot."""
    from autopilot.timing import TimingStat

    rng = random.Random(3)
    st = TimingStat()
    for _ in range(5000):
        st.add(rng.lognormvariate(5.0, 1.2))  # ~150 us median, tail into milliseconds
    hist = [list(h) for h in st.histogram()]
    qs = (50.0, 90.0, 99.0, 99.9)
    assert b.histogram_percentiles(hist, qs, st.min, st.max) == st.percentiles(qs)


def test_merge_figure_exact_n_mean_min_max():
    h1, h2 = one_us_histogram([1, 2, 3]), one_us_histogram([10, 20])
    s1 = {"n": 3, "mean": 2.0, "min": 1.0, "max": 3.0}
    s2 = {"n": 2, "mean": 15.0, "min": 10.0, "max": 20.0}
    m = b.merge_figure([(h1, s1), (h2, s2)])
    assert m["n"] == 5 and m["mean"] == pytest.approx(36.0 / 5)
    assert (m["min"], m["max"]) == (1.0, 20.0)
    assert m["p50"] == 3.5  # rank 3 of 5 is 3: its bin [3, 4), midpoint
    assert m["max"] == 20.0 and m["p999"] == 20.0  # 20.5 clamped to the exact max


def test_paper_ekf_text_is_the_experiments_file():
    shipped = tomllib.loads(b.PAPER_EKF_TOML)
    assert shipped == tomllib.loads((ROOT / "experiments/sil/estimator_paper.toml").read_text())


def test_phase_params_name_the_ekf_file_written_beside_them(tmp_path):
    params = tomllib.loads(b.phase_params("trajectory", tmp_path).read_text())
    ekf = Path(params["estimator"]["params"])
    assert ekf.parent == tmp_path and tomllib.loads(ekf.read_text())["ekf"]
    assert params["flight"]["autostart_trajectory"] == "paper"


def test_groundstation_never_imports_the_other_programs():
    code = (
        "import sys, groundstation.cli, groundstation.bench\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
        "{'autopilot', 'simplant', 'bench', 'experiments'})\n"
        "print(bad)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


# --- the soak ---------------------------------------------------------------------------------
def window(scale: float, n: int = 500) -> dict:
    return {"n": n, "p50": 10 * scale, "p90": 20 * scale, "p99": 30 * scale,
            "p999": 40 * scale, "max": 50 * scale}  # fmt: skip


def test_window_cdf_interpolates_between_the_known_quantiles():
    w = window(1.0)
    assert b.window_cdf(w, 10.0) == pytest.approx(0.5)
    assert b.window_cdf(w, 25.0) == pytest.approx(0.945)  # half way from p90 to p99
    assert b.window_cdf(w, 30.0) == pytest.approx(0.99)
    assert b.window_cdf(w, 50.0) == 1.0 and b.window_cdf(w, 1e9) == 1.0
    assert b.window_cdf(w, 5.0) == pytest.approx(0.25)


def test_pooled_quantile_of_alike_and_of_different_windows():
    assert b.pooled_quantile([window(1.0)] * 5, 99.0) == pytest.approx(30.0)
    # A (x1) and B (x2), equal n: F_A(x) = 1 above 50; F_B(x) = 0.98 at 40 + 20 * 0.08 / 0.09.
    x = b.pooled_quantile([window(1.0), window(2.0)], 99.0)
    assert x == pytest.approx(40.0 + 20.0 * 0.08 / 0.09, rel=1e-9)
    # Weighted by n: mostly A, the answer moves towards A's p99 but stays within [30, 60].
    y = b.pooled_quantile([window(1.0, 1500), window(2.0, 500)], 99.0)
    assert 30.0 < y < x
    rng = random.Random(1)
    ws = [window(rng.uniform(0.5, 4.0), rng.randrange(100, 600)) for _ in range(30)]
    z = b.pooled_quantile(ws, 99.0)
    assert min(w["p99"] for w in ws) <= z <= max(w["p99"] for w in ws)
    assert math.isnan(b.pooled_quantile([], 99.0))


def test_linear_slope():
    assert b.linear_slope([0, 1, 2, 3], [5, 7, 9, 11]) == pytest.approx(2.0)
    assert b.linear_slope([1], [3]) == 0.0 and b.linear_slope([2, 2], [1, 5]) == 0.0


def payloads(seconds: float, late_at: dict[float, int], p99_of=lambda t: 100.0):
    """The `timing` topic at 10 Hz of a 500 Hz loop with a 500-iteration window."""
    out, late = [], 0
    for i in range(int(seconds * 10)):
        t = i / 10.0
        late += late_at.get(round(t, 1), 0)
        pe = {"n": 500, "p50": 10.0, "p90": 50.0, "p99": p99_of(t), "p999": 2 * p99_of(t),
              "max": 3 * p99_of(t)}  # fmt: skip
        out.append((t, {"iterations": 50 * (i + 1), "window": 500, "late_iterations": late,
                        "period_error_us": pe}))  # fmt: skip
    return out


def test_disjoint_windows_take_one_per_window_of_iterations():
    ws = b.disjoint_windows(payloads(10.0, {}))
    assert [w.iterations for w in ws] == [50 + 500 * k for k in range(10)]


def test_minute_bins_count_misses_and_pool_p99():
    ws = b.disjoint_windows(payloads(190.0, {5.0: 3, 70.0: 2, 175.0: 1}))
    bins = b.minute_bins(ws, 10.0, 190.0, 60.0)
    assert [(m["t_start_s"], m["t_end_s"]) for m in bins] == [(10, 70), (70, 130), (130, 190)]
    assert [m["deadline_misses"] for m in bins] == [0, 2, 1]  # the one at 5 s is warm-up
    assert all(m["period_error_p99_us"] == pytest.approx(100.0) for m in bins)
    assert sum(m["windows"] for m in bins) == len([w for w in ws if w.t_s >= 10.0])


def samples(rss_of, t_end=600.0, every=10.0):
    return [
        b.SoakSample(t, {"simplant": 40_000, "autopilot": int(rss_of(t))}, 100.0, 0, 1.0)
        for t in [k * every for k in range(int(t_end / every) + 1)]
    ]


def test_rss_summary_and_memory_verdict():
    flat = samples(lambda t: 66_000 + (300 if t < 30 else 0) + 50 * math.sin(t))
    r = b.rss_summary(flat, "autopilot", 30.0)
    assert r["start_t_s"] == 30.0 and r["end_t_s"] == 600.0 and r["samples"] == 58
    assert abs(r["slope_kb_per_min"]) < 10.0
    minutes = [{"t_start_s": 0, "t_end_s": 60, "period_error_p99_us": 100.0,
                "deadline_misses": 0}]  # fmt: skip
    rss = {p: b.rss_summary(flat, p, 30.0) for p in ("simplant", "autopilot")}
    assert b.soak_verdict(rss, minutes)["memory_flat"]
    leak = samples(lambda t: 66_000 + 4.0 * t)  # 240 kB/min: 2.3 MB over the 9.5 min
    rss["autopilot"] = b.rss_summary(leak, "autopilot", 30.0)
    assert rss["autopilot"]["slope_kb_per_min"] == pytest.approx(240.0)
    v = b.soak_verdict(rss, minutes)
    assert not v["memory_flat"] and v["memory_flat_per_process"] == {
        "simplant": True,
        "autopilot": False,
    }


def bins_of(p99s: list[float], misses: list[int] | None = None) -> list[dict]:
    misses = misses or [0] * len(p99s)
    return [
        {
            "t_start_s": 60 * i,
            "t_end_s": 60 * (i + 1),
            "period_error_p99_us": p,
            "deadline_misses": m,
        }
        for i, (p, m) in enumerate(zip(p99s, misses, strict=True))
    ]


def test_drift_verdict():
    rss = {"simplant": b.rss_summary(samples(lambda t: 1), "simplant", 30.0)}
    ok = b.soak_verdict(rss, bins_of([120, 140, 110, 130, 125]))
    assert ok["no_deadline_drift"] and ok["p99_first_us"] == 120 and ok["p99_last_us"] == 125
    assert not b.soak_verdict(rss, bins_of([100, 150, 180, 210]))["no_deadline_drift"]  # > 2x
    ramp = b.soak_verdict(rss, bins_of([60, 100, 140, 180, 110]))  # last < 2x, rising trend
    assert ramp["p99_trend_rise_us"] == pytest.approx(72.0) and not ramp["no_deadline_drift"]
    misses = b.soak_verdict(rss, bins_of([100, 100, 100], [1, 0, 5]))
    assert not misses["no_deadline_drift"]


def test_soak_report_is_complete_from_synthetic_data():
    cfg = b.SoakConfig(duration_s=190.0, warmup_s=10.0)
    rep = b.soak_report(cfg, samples(lambda t: 66_000, 190.0), payloads(190.0, {}), 190.0, {})
    for k in ("rss", "minutes", "verdict", "samples", "windows"):
        assert k in rep
    assert rep["windows"][0] == [0.0, 100.0, 300.0, 0]  # t, p99, max, late so far
    assert len(rep["minutes"]) == 3 and rep["timing_windows"] == 190  # one per second
    assert rep["verdict"]["memory_flat"] and rep["verdict"]["no_deadline_drift"]
    text = b.soak_text(rep)
    assert "memory flat" in text and "RSS autopilot" in text


def test_usage_errors_before_any_process_starts(tmp_path):
    from groundstation.link import UsageError

    with pytest.raises(UsageError, match="real time"):
        b.run_request(b.BenchRequest(soak=True, lockstep=True), "gs bench", lambda s: None)
    with pytest.raises(UsageError, match="unknown phases"):
        b.run_request(
            b.BenchRequest(phases=("hover", "bogus"), json_path=tmp_path / "x.json"), "gs", print
        )
    assert not (tmp_path / "x.json").exists()


def test_scheduling_options_win_over_the_recommendation():
    assert b.BenchRequest(no_rt=True).sched() == dict.fromkeys(
        ("plant_cpu", "autopilot_cpu", "priority")
    )
    s = b.BenchRequest(no_rt=True, priority=10, autopilot_cpu=0).sched()
    assert s == {"plant_cpu": None, "autopilot_cpu": 0, "priority": 10}
