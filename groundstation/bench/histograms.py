"""Percentiles from the autopilot's documented histogram format (not its code), merged over
phases; the figures `gs bench` reports."""


from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence

FIGURES = ("period_error_us", "sensor_to_actuator_us", "controller_us", "estimator_us")
PCTS = (50.0, 90.0, 99.0, 99.9)
CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


# --------------------------------------------------------------------------------------------
# percentiles from the autopilot's histograms (its documented format, not its code)
# --------------------------------------------------------------------------------------------
def merge_histograms(hists: Iterable[Iterable[Sequence[float]]]) -> list[tuple[float, float, int]]:
    """Several [[lower_us, upper_us, count], ...] histograms on the same bins -> one, sorted."""
    acc: dict[tuple[float, float], int] = {}
    for hist in hists:
        for lo, hi, c in hist:
            acc[(float(lo), float(hi))] = acc.get((float(lo), float(hi)), 0) + int(c)
    return [(lo, hi, c) for (lo, hi), c in sorted(acc.items()) if c]


def histogram_percentiles(
    hist: Iterable[Sequence[float]],
    qs: Iterable[float],
    lo: float = -math.inf,
    hi: float = math.inf,
) -> list[float]:
    """Percentiles (0..100) of a [[lower_us, upper_us, count], ...] histogram: nearest rank
    (the bin of the ceil(q/100 n)-th smallest sample), as the bin's midpoint clamped to
    [lo, hi] (the exact min/max when known); NaN when empty. The autopilot's own rule
    (docs/timing.md), so merged phases give what one long run would have."""
    bins = sorted((float(a), float(b), int(c)) for a, b, c in hist if c)
    total = sum(c for _, _, c in bins)
    qs = list(qs)
    if total == 0:
        return [math.nan] * len(qs)
    out = []
    for q in qs:
        rank = min(total, max(1, math.ceil(total * q / 100.0 - 1e-9)))
        seen = 0
        for a, b, c in bins:
            seen += c
            if seen >= rank:
                out.append(min(max(0.5 * (a + b), lo), hi))
                break
    return out


def merge_figure(parts: list[tuple[list, dict]]) -> dict:
    """One figure over several runs (histogram, summary): percentiles from the summed
    histograms, exact n, mean, min and max from the runs' summaries."""
    n, total, lo, hi = 0, 0.0, math.inf, -math.inf
    for _hist, summ in parts:
        k = int(summ.get("n") or 0)
        if k:
            n += k
            total += summ["mean"] * k
            lo, hi = min(lo, summ["min"]), max(hi, summ["max"])
    if n == 0:
        return {"n": 0}
    merged = merge_histograms(h for h, _ in parts)
    p50, p90, p99, p999 = histogram_percentiles(merged, PCTS, lo, hi)
    return {"n": n, "mean": total / n, "min": lo, "p50": p50, "p90": p90, "p99": p99,
            "p999": p999, "max": hi}  # fmt: skip


def merge_plant(summaries: list[dict]) -> dict:
    """The plant prints percentiles only: the merged percentile lies between the runs', so the
    largest is reported (an upper bound); n, mean and max are exact."""
    s = [x for x in summaries if x.get("count")]
    if not s:
        return {"n": 0}
    n = sum(x["count"] for x in s)
    out = {"n": n, "mean": sum(x["mean"] * x["count"] for x in s) / n}
    for k in ("p50", "p90", "p99", "p999", "max"):
        out[k] = max(x[k] for x in s)
    if len(s) > 1:
        out["note"] = "percentiles: the largest of the phases' (an upper bound)"
    return out
