"""The soak's figures as pure functions: memory slope, pooled rolling percentiles, minute
bins, the verdict (memory flat, no drift), its text and plot."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from groundstation.bench.report import (
    figure_table,
    pyplot,
)

# --------------------------------------------------------------------------------------------
# the soak: one pair for a long time, memory and deadline drift
# --------------------------------------------------------------------------------------------

MEMORY_BOUND_KB_PER_10MIN = 1024.0  # "memory flat": < 1 MB of growth per 10 min after warm-up
DRIFT_FACTOR = 2.0  # "no drift": the last minute's p99 within 2x the first minute's


@dataclass
class SoakConfig:
    rate_hz: float = 500.0
    duration_s: float = 600.0  # wall, from the autopilot's start line
    warmup_s: float = 30.0  # RSS "start" and the per-minute series begin here
    sample_s: float = 10.0  # RSS and timing sample period
    minute_s: float = 60.0  # length of a per-minute bin
    plant_cpu: int | None = None
    autopilot_cpu: int | None = None
    priority: int | None = None
    trajectories: tuple[str, ...] = ("circle", "figure8")
    takeoff_alt_m: float = 5.0
    seed: int = 0


def linear_slope(xs: Sequence[float], ys: Sequence[float]) -> float:
    """Least-squares slope dy/dx; 0 with fewer than two distinct x."""
    n = len(xs)
    if n < 2:
        return 0.0
    mx, my = sum(xs) / n, sum(ys) / n
    sxx = sum((x - mx) ** 2 for x in xs)
    if sxx == 0.0:
        return 0.0
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / sxx


_CDF_POINTS = (("p50", 0.5), ("p90", 0.9), ("p99", 0.99), ("p999", 0.999), ("max", 1.0))


def window_cdf(w: dict, x: float) -> float:
    """P(value <= x) of one rolling window {n, p50, p90, p99, p999, max} (the `timing`
    topic's figure), linear between its known quantiles (from 0 at 0 to 0.5 at p50)."""
    px, pf = 0.0, 0.0
    for k, f in _CDF_POINTS:
        v = float(w[k])
        if x < v:
            return pf + (f - pf) * (x - px) / (v - px) if v > px else pf
        px, pf = v, f
    return 1.0


def pooled_quantile(windows: Sequence[dict], q: float) -> float:
    """The q-th percentile (0..100) of the samples of several disjoint windows, each known by
    its quantiles only: x with sum(n_w F_w(x)) = q/100 sum(n_w), F_w as `window_cdf`. Exact
    when the windows are alike, and always between the smallest and largest window's own
    q-th percentile (a mixture's quantile lies between its components'). NaN if empty."""
    ws = [w for w in windows if w.get("n")]
    if not ws:
        return math.nan
    key = {50.0: "p50", 90.0: "p90", 99.0: "p99", 99.9: "p999"}.get(q)
    if key is None:
        raise ValueError(f"q must be one of 50, 90, 99, 99.9, got {q}")
    lo, hi = min(float(w[key]) for w in ws), max(float(w[key]) for w in ws)
    total = sum(w["n"] for w in ws)
    target = q / 100.0
    for _ in range(60):  # bisection on a monotone function: 60 halvings reach float precision
        mid = 0.5 * (lo + hi)
        if sum(w["n"] * window_cdf(w, mid) for w in ws) / total < target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@dataclass
class SoakSample:
    t_s: float  # since the autopilot's start line
    rss_kb: dict[str, int | None]
    period_error_p99_us: float | None  # the latest rolling window's (1 s)
    late_iterations: int | None
    load1: float


@dataclass
class TimingWindow:
    t_s: float
    iterations: int
    late_iterations: int
    period_error_us: dict  # {n, p50, p90, p99, p999, max} of the window


def disjoint_windows(payloads: Sequence[tuple[float, dict]]) -> list[TimingWindow]:
    """From the `timing` topic's samples (10 Hz, each over the last `window` iterations) the
    ones that do not overlap: the next is taken once `window` more iterations have run."""
    out: list[TimingWindow] = []
    last = -math.inf
    for t, p in payloads:
        it, win = int(p["iterations"]), int(p.get("window") or 1)
        if it - last >= win and p.get("period_error_us", {}).get("n"):
            out.append(TimingWindow(t, it, int(p["late_iterations"]), p["period_error_us"]))
            last = it
    return out


def minute_bins(
    windows: Sequence[TimingWindow], t_start: float, t_end: float, minute_s: float
) -> list[dict]:
    """[t_start, t_end] in equal bins of about `minute_s`: per bin the pooled period-error
    p99, the largest window max and the deadline misses (late iterations) in it."""
    n_bins = max(1, round((t_end - t_start) / minute_s))
    width = (t_end - t_start) / n_bins
    before = [w for w in windows if w.t_s < t_start]
    late0 = before[-1].late_iterations if before else 0
    out = []
    for i in range(n_bins):
        a, b = t_start + i * width, t_start + (i + 1) * width
        ws = [w for w in windows if a <= w.t_s < b or (i == n_bins - 1 and w.t_s == b)]
        late1 = ws[-1].late_iterations if ws else late0
        out.append(
            {
                "t_start_s": round(a, 1),
                "t_end_s": round(b, 1),
                "windows": len(ws),
                "period_error_p99_us": _r1(pooled_quantile([w.period_error_us for w in ws], 99.0)),
                "period_error_max_us": _r1(
                    max((w.period_error_us["max"] for w in ws), default=None)
                ),
                "deadline_misses": late1 - late0,
            }
        )
        late0 = late1
    return out


def _r1(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else round(v, 1)


def rss_summary(samples: Sequence[SoakSample], proc: str, warmup_s: float) -> dict:
    """RSS after warm-up and at the end (kB), growth, least-squares slope (kB/min)."""
    pts = [(s.t_s, s.rss_kb[proc]) for s in samples if s.t_s >= warmup_s and s.rss_kb.get(proc)]
    if not pts:
        return {"samples": 0}
    ts, kb = [t for t, _ in pts], [float(v) for _, v in pts]
    return {
        "samples": len(pts),
        "start_t_s": round(ts[0], 1),
        "start_kb": int(kb[0]),
        "end_t_s": round(ts[-1], 1),
        "end_kb": int(kb[-1]),
        "growth_kb": int(kb[-1] - kb[0]),
        "slope_kb_per_min": round(60.0 * linear_slope(ts, kb), 1),
    }


def soak_verdict(rss: dict[str, dict], minutes: list[dict]) -> dict:
    """Memory flat: every process grew < 1 MB per 10 min after warm-up (end - start, scaled
    to the span, and the fitted slope). No deadline drift: the last bin's p99 within 2x the
    first's, the fitted p99 trend rising less than the first bin's p99 over the run, and the
    last bin's misses within 2x the first's (at least 1)."""
    mem = {}
    for proc, r in rss.items():
        if not r.get("samples"):
            mem[proc] = False
            continue
        span_min = max((r["end_t_s"] - r["start_t_s"]) / 60.0, 1e-9)
        allowed = MEMORY_BOUND_KB_PER_10MIN * max(1.0, span_min / 10.0)
        mem[proc] = (
            r["growth_kb"] < allowed and r["slope_kb_per_min"] < MEMORY_BOUND_KB_PER_10MIN / 10.0
        )
    valid = [m for m in minutes if m["period_error_p99_us"] is not None]
    p99 = [m["period_error_p99_us"] for m in valid]
    drift_ok = False
    rise = None
    if p99:
        mids = [0.5 * (m["t_start_s"] + m["t_end_s"]) for m in valid]
        rise = linear_slope(mids, p99) * (mids[-1] - mids[0]) if len(mids) > 1 else 0.0
        misses_ok = minutes[-1]["deadline_misses"] <= DRIFT_FACTOR * max(
            1, minutes[0]["deadline_misses"]
        )
        drift_ok = p99[-1] <= DRIFT_FACTOR * p99[0] and rise < p99[0] and misses_ok
    return {
        "memory_flat": all(mem.values()) and bool(mem),
        "memory_flat_per_process": mem,
        "memory_bound": f"< {MEMORY_BOUND_KB_PER_10MIN:g} kB per 10 min after warm-up",
        "no_deadline_drift": drift_ok,
        "p99_first_us": p99[0] if p99 else None,
        "p99_last_us": p99[-1] if p99 else None,
        "p99_trend_rise_us": _r1(rise),
        "drift_bound": "last bin p99 <= 2x first; fitted rise < first bin p99; "
        "last bin misses <= 2x max(1, first)",
    }


def soak_report(
    cfg: SoakConfig,
    samples: Sequence[SoakSample],
    payloads: Sequence[tuple[float, dict]],
    t_end: float,
    extra: dict,
) -> dict:
    """soak.json from what was recorded (pure: the unit tests feed it synthetic data)."""
    windows = disjoint_windows(payloads)
    rss = {p: rss_summary(samples, p, cfg.warmup_s) for p in ("simplant", "autopilot")}
    minutes = minute_bins(windows, min(cfg.warmup_s, t_end), t_end, cfg.minute_s)
    return {
        "mode": "soak",
        "rate_hz": cfg.rate_hz,
        "duration_s": round(t_end, 1),
        "warmup_s": cfg.warmup_s,
        "sample_s": cfg.sample_s,
        **extra,
        "rss": rss,
        "minutes": minutes,
        "timing_windows": len(windows),
        "verdict": soak_verdict(rss, minutes),
        "samples": [
            {
                "t_s": round(s.t_s, 2),
                "rss_kb": s.rss_kb,
                "period_error_p99_us": _r1(s.period_error_p99_us),
                "late_iterations": s.late_iterations,
                "load1": round(s.load1, 2),
            }
            for s in samples
        ],
        # Each 1 s window: [t_s, period error p99, max (us), late iterations so far].
        "windows": [
            [round(w.t_s, 2), w.period_error_us["p99"], w.period_error_us["max"], w.late_iterations]
            for w in windows
        ],
    }


def soak_text(rep: dict) -> str:
    v = rep["verdict"]
    lines = [
        f"quadsil soak: real time {rep['rate_hz']:g} Hz, {rep['duration_s']:.0f} s, warm-up "
        f"{rep['warmup_s']:g} s, trajectories flown {rep.get('trajectories_flown')}",
        f"command: {rep.get('command')}",
        f"load average before {rep.get('load_average_before')}, after "
        f"{rep.get('load_average_after')}",
        "",
    ]
    for proc, r in rep["rss"].items():
        if r.get("samples"):
            lines.append(
                f"RSS {proc}: {r['start_kb']} kB at {r['start_t_s']:g} s -> {r['end_kb']} kB at "
                f"{r['end_t_s']:g} s ({r['growth_kb']:+d} kB, {r['slope_kb_per_min']:+.1f} kB/min)"
            )
    lines.append("")
    lines.append(f"{'bin (s)':<16}{'windows':>8}{'p99 (us)':>10}{'max (us)':>10}{'misses':>8}")
    for m in rep["minutes"]:
        lines.append(
            f"{m['t_start_s']:>6.0f}-{m['t_end_s']:<8.0f}{m['windows']:>8}"
            f"{m['period_error_p99_us'] or math.nan:>10.1f}"
            f"{m['period_error_max_us'] or math.nan:>10.1f}{m['deadline_misses']:>8}"
        )
    if rep.get("run"):
        lines += ["", "whole run (autopilot histograms):", *figure_table(rep["run"])]
        lines.append(f"deadline misses: {rep['run'].get('deadline_misses')}")
    lines += [
        "",
        f"memory flat ({v['memory_bound']}): {'yes' if v['memory_flat'] else 'NO'}",
        f"no deadline drift ({v['drift_bound']}): {'yes' if v['no_deadline_drift'] else 'NO'}",
    ]
    return "\n".join(lines) + "\n"


def plot_soak(rep: dict, path: Path) -> None:
    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    for proc in ("simplant", "autopilot"):
        pts = [(s["t_s"], s["rss_kb"].get(proc)) for s in rep["samples"]]
        pts = [(t, v / 1024.0) for t, v in pts if v]
        if pts:
            ax1.plot([t for t, _ in pts], [v for _, v in pts], marker=".", label=proc)
    ax1.axvline(rep["warmup_s"], color="k", ls=":", lw=0.8, label="end of warm-up")
    ax1.set_ylabel("RSS (MB)")
    ax1.legend(fontsize=8)
    win = rep["windows"]
    if win:
        ax2.plot([w[0] for w in win], [w[1] for w in win], lw=0.5, alpha=0.5, label="1 s windows")
    for m in rep["minutes"]:
        if m["period_error_p99_us"] is not None:
            ax2.hlines(m["period_error_p99_us"], m["t_start_s"], m["t_end_s"], colors="C3", lw=2)
    ax2.plot([], [], color="C3", lw=2, label="per-minute p99 (pooled)")
    ax2.set_yscale("log")
    ax2.set_ylabel("period error p99 (us)")
    ax2.set_xlabel("s since the autopilot started")
    ax2.legend(fontsize=8)
    v = rep["verdict"]
    fig.suptitle(
        f"soak {rep['rate_hz']:g} Hz, {rep['duration_s']:.0f} s: memory flat "
        f"{'yes' if v['memory_flat'] else 'NO'}, "
        f"no drift {'yes' if v['no_deadline_drift'] else 'NO'}"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
