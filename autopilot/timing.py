"""Always-on timing instrumentation: fixed-bin histograms in microseconds, O(1) per sample.

Figures (the names are the keys of `results/bench/bench.json` and of the zenoh `timing` topic):

- `period_error_us`: |actual period - nominal period| of the control loop (jitter);
- `sensor_to_actuator_us`: HIL_SENSOR received -> HIL_ACTUATOR_CONTROLS sent;
- `controller_us`: controller compute time per iteration;
- `estimator_us`: estimator compute time per iteration (summed over the sensor messages it ate).

The plant's `round_trip_us` uses the same `TimingStat`.

Binning is HDR-like: 1 us wide bins below 128 us, then 64 log-spaced bins per octave up to
2^27 us (134 s), so a percentile read from the bins is within 1/128 (0.8 %) of the truth, or
0.5 us below 128 us. Values beyond the range land in the last bin (the exact max is kept
separately). A sample costs a frexp, a few integer ops and four list increments (~0.7 us
in CPython on this machine); bins come in groups of 64 with running group totals, so a
read of five percentiles walks 22 group totals and accumulates only the groups the ranks
fall in (~14 us per figure, ~50 us for `LoopTiming.payload()` of all four).

Each stat keeps two histograms: the whole run (for the report) and a rolling window of the
last `window` samples (for live telemetry), the latter via a ring buffer of bin indices, so
evicting the oldest sample is O(1) too.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from collections.abc import Iterable, Sequence
from itertools import accumulate
from math import frexp

LINEAR_US = 128  # 1 us bins in [0, 128) us
SUB_BINS = 64  # log bins per octave above that
_LIN_EXP = 8  # frexp exponent of values in [128, 256): 128 = 0.5 * 2**8
MAX_EXP = 28  # last octave: [2**26, 2**27) us, frexp exponent 27; beyond -> last bin
N_BINS = LINEAR_US + (MAX_EXP - _LIN_EXP) * SUB_BINS
GROUP = 64  # bins per group total (N_BINS is a multiple): percentile reads skip empty groups
N_GROUPS = N_BINS // GROUP

FIGURES = ("period_error_us", "sensor_to_actuator_us", "controller_us", "estimator_us")
DEFAULT_PERCENTILES = (50.0, 90.0, 99.0, 99.9)


def bin_index(value_us: float) -> int:
    """Bin of a value in microseconds (negative or NaN values count as 0)."""
    if not value_us >= LINEAR_US:  # also catches NaN
        return int(value_us) if value_us > 0.0 else 0
    m, e = math.frexp(value_us)  # value = m * 2**e, m in [0.5, 1)
    if e >= MAX_EXP:
        return N_BINS - 1
    return LINEAR_US + (e - _LIN_EXP) * SUB_BINS + int((m - 0.5) * (2 * SUB_BINS))


def bin_edges(index: int) -> tuple[float, float]:
    """[lower, upper) edges of a bin, in microseconds."""
    if index < LINEAR_US:
        return float(index), float(index + 1)
    octave, sub = divmod(index - LINEAR_US, SUB_BINS)
    scale = 2.0 ** (octave + _LIN_EXP)
    width = scale / (2 * SUB_BINS)
    lower = 0.5 * scale + sub * width
    return lower, lower + width


def _bin_value(index: int) -> float:
    lo, hi = bin_edges(index)
    return 0.5 * (lo + hi)


def group_counts(counts: Sequence[int]) -> list[int]:
    """Per-group totals (GROUP bins each) of a histogram."""
    return [sum(counts[g : g + GROUP]) for g in range(0, len(counts), GROUP)]


def percentiles_from_counts(
    counts: Sequence[int],
    qs: Iterable[float],
    lo: float = -math.inf,
    hi: float = math.inf,
    groups: Sequence[int] | None = None,
) -> list[float]:
    """Percentiles (0..100) of the samples counted in `counts`, as bin midpoints clamped to
    [lo, hi] (the exact min/max when known); NaN for an empty histogram. Nearest rank: the
    q-th percentile is the bin of the ceil(q/100 * n)-th smallest sample.

    `groups` (totals per GROUP bins, see `group_counts`) makes it cheap: a walk over the 22
    group totals, then a scan of only the groups the ranks fall in."""
    qs = list(qs)
    g = group_counts(counts) if groups is None else groups
    total = sum(g)
    if total == 0:
        return [math.nan] * len(qs)
    out = [math.nan] * len(qs)
    gi, below = 0, 0  # current group, samples in the groups before it
    fine: list[int] | None = None  # cumulative counts inside group gi
    for k in sorted(range(len(qs)), key=qs.__getitem__):
        rank = min(total, max(1, math.ceil(total * qs[k] / 100.0 - 1e-9)))
        while below + g[gi] < rank:
            below += g[gi]
            gi += 1
            fine = None
        if fine is None:
            base = gi * GROUP
            fine = list(accumulate(counts[base : base + GROUP], initial=below))[1:]
        idx = gi * GROUP + bisect_left(fine, rank)
        out[k] = min(max(_bin_value(idx), lo), hi)
    return out


class TimingStat:
    """One figure: run histogram + rolling window histogram, exact count/min/max/sum."""

    __slots__ = (
        "_pos",
        "_ring",
        "count",
        "counts",
        "groups",
        "max",
        "min",
        "roll_counts",
        "roll_groups",
        "sum",
        "window",
    )

    def __init__(self, window: int = 1000) -> None:
        if window < 1:
            raise ValueError(f"window must be >= 1 sample, got {window}")
        self.window = window
        self.counts = [0] * N_BINS  # whole run
        self.roll_counts = [0] * N_BINS  # last `window` samples
        self.groups = [0] * N_GROUPS  # totals per GROUP bins of the two above
        self.roll_groups = [0] * N_GROUPS
        self._ring: list[int] = []
        self._pos = 0
        self.count = 0
        self.sum = 0.0
        self.min = math.inf
        self.max = -math.inf

    def add(self, value_us: float) -> None:
        """Record one sample (microseconds). O(1)."""
        # bin_index written in (four samples per control period)
        if not value_us >= LINEAR_US:  # also catches NaN
            i = int(value_us) if value_us > 0.0 else 0
        else:
            m, e = frexp(value_us)
            if e >= MAX_EXP:
                i = N_BINS - 1
            else:
                i = LINEAR_US + (e - _LIN_EXP) * SUB_BINS + int((m - 0.5) * (2 * SUB_BINS))
        gi = i // GROUP
        self.counts[i] += 1
        self.groups[gi] += 1
        rc, rg = self.roll_counts, self.roll_groups
        rc[i] += 1
        rg[gi] += 1
        ring = self._ring
        if len(ring) < self.window:
            ring.append(i)
        else:
            p = self._pos
            old = ring[p]
            rc[old] -= 1
            rg[old // GROUP] -= 1
            ring[p] = i
            self._pos = p + 1 if p + 1 < self.window else 0
        self.count += 1
        if value_us == value_us:  # NaN never reaches min/max/sum
            self.sum += value_us
            if value_us < self.min:
                self.min = value_us
            if value_us > self.max:
                self.max = value_us

    @property
    def rolling_count(self) -> int:
        return len(self._ring)

    def percentiles(
        self, qs: Iterable[float] = DEFAULT_PERCENTILES, rolling: bool = False
    ) -> list[float]:
        """Percentiles of the run (default) or of the rolling window, in microseconds."""
        if rolling:
            return percentiles_from_counts(self.roll_counts, qs, groups=self.roll_groups)
        return percentiles_from_counts(self.counts, qs, self.min, self.max, self.groups)

    def rolling_summary(self) -> dict[str, float | int]:
        """{n, p50, p90, p99, p999, max} over the rolling window (max = its top bin)."""
        p50, p90, p99, p999, pmax = self.percentiles((50.0, 90.0, 99.0, 99.9, 100.0), True)
        return {
            "n": len(self._ring),
            "p50": p50,
            "p90": p90,
            "p99": p99,
            "p999": p999,
            "max": min(pmax, self.max),
        }

    def run_summary(self) -> dict[str, float | int]:
        """{n, mean, min, p50, p90, p99, p999, max} over the whole run (min/max exact)."""
        p50, p90, p99, p999 = self.percentiles(DEFAULT_PERCENTILES)
        n = self.count
        return {
            "n": n,
            "mean": self.sum / n if n else math.nan,
            "min": self.min if n else math.nan,
            "p50": p50,
            "p90": p90,
            "p99": p99,
            "p999": p999,
            "max": self.max if n else math.nan,
        }

    def histogram(self, rolling: bool = False) -> list[tuple[float, float, int]]:
        """Non-empty bins as (lower_us, upper_us, count), for plots and JSON reports."""
        counts = self.roll_counts if rolling else self.counts
        return [(*bin_edges(i), c) for i, c in enumerate(counts) if c]

    def reset(self) -> None:
        self.__init__(self.window)  # type: ignore[misc]


LATE_EVENTS_MAX = 1000  # late iterations kept with their time (a bounded list: no growth)


class LoopTiming:
    """The autopilot loop's four figures plus late-iteration accounting.

    Per iteration the loop calls `tick(start_s)` with the iteration's start on its clock
    (the monotonic clock in real time, simulation time in lockstep: then the error is the
    plant's step irregularity, normally 0) and `add(figure, value_us)` for the others.
    An iteration is *late* when its period exceeds the nominal one by more than
    `late_after_us` (default: one whole period, i.e. a deadline missed by a full period).
    """

    def __init__(
        self, rate_hz: float, window: int | None = None, late_after_us: float | None = None
    ) -> None:
        if not rate_hz > 0.0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self.rate_hz = float(rate_hz)
        self.period_us = 1e6 / self.rate_hz
        win = window if window is not None else max(1, round(self.rate_hz))  # ~1 s
        self.late_after_us = self.period_us if late_after_us is None else float(late_after_us)
        self.stats: dict[str, TimingStat] = {f: TimingStat(win) for f in FIGURES}
        self._period = self.stats["period_error_us"]
        self.late_iterations = 0
        self.iterations = 0
        self.worst_period_error_us = 0.0  # signed: the largest lateness seen
        self._last_start_s: float | None = None
        self._window_pending = False
        # Iterations more than half a period late, with their start on the loop's clock (the
        # monotonic clock in real time: the same clock in every process), so a benchmark can
        # tell a stall of ours from one the whole machine had (groundstation.bench.floor).
        self.late_events: list[tuple[float, float]] = []
        self._event_after_us = 0.5 * self.period_us

    def mark_window(self) -> None:
        """Start the measurement window at the next iteration: the run's figures and
        counters begin again there (SIGUSR1 to the autopilot; `gs bench` sends it when its
        window opens, so start-up and take-off do not count). Safe from a signal handler:
        it only sets a flag that the loop thread acts on."""
        self._window_pending = True

    def tick(self, start_s: float) -> float:
        """Mark the start of an iteration; returns the signed period error in us (0 on the
        first call, and after `restart()`)."""
        if self._window_pending:
            self._window_pending = False
            for st in self.stats.values():
                st.reset()
            self.late_iterations = self.iterations = 0
            self.worst_period_error_us = 0.0
            self._last_start_s = None
            self.late_events.clear()
        self.iterations += 1
        last = self._last_start_s
        self._last_start_s = start_s
        if last is None:
            return 0.0
        err_us = (start_s - last) * 1e6 - self.period_us
        self._period.add(err_us if err_us >= 0.0 else -err_us)
        if err_us > self.late_after_us:
            self.late_iterations += 1
        if err_us > self._event_after_us and len(self.late_events) < LATE_EVENTS_MAX:
            self.late_events.append((start_s, err_us))
        if err_us > self.worst_period_error_us:
            self.worst_period_error_us = err_us
        return err_us

    def restart(self) -> None:
        """Forget the last start (after a pause or a plant reset) so no bogus period counts."""
        self._last_start_s = None

    def add(self, figure: str, value_us: float) -> None:
        """Record one sample of `sensor_to_actuator_us`, `controller_us` or `estimator_us`."""
        self.stats[figure].add(value_us)

    def payload(self) -> dict[str, object]:
        """The zenoh `timing` payload: rolling percentiles of each figure + counters."""
        out: dict[str, object] = {f: s.rolling_summary() for f, s in self.stats.items()}
        out["rate_hz"] = self.rate_hz
        out["iterations"] = self.iterations
        out["late_iterations"] = self.late_iterations
        out["window"] = self._period.window
        return out

    def report(self) -> dict[str, object]:
        """The whole run, shaped like `results/bench/bench.json` (minus the plant's figure)."""
        out: dict[str, object] = {f: s.run_summary() for f, s in self.stats.items()}
        out["deadline_misses"] = self.late_iterations
        out["iterations"] = self.iterations
        out["rate_hz"] = self.rate_hz
        out["worst_period_error_us"] = self.worst_period_error_us
        out["late_events"] = [[round(t, 6), round(e, 1)] for t, e in self.late_events]
        return out
