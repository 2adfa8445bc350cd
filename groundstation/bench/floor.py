"""The machine's own floor for `gs bench`: a reference probe measured the way the autopilot is.

The autopilot's `period_error_us` is the jitter of the whole sensor path: the plant's timer
wake-up and send, loopback delivery, the autopilot's wake-up and parse (docs/timing.md). A
figure from a loaded or virtual machine mixes what the machine does to any program (the
hypervisor takes the CPU away: `steal` in /proc/stat; another task holds the core; the kernel
delivers late) with what our code does (garbage collection, allocation, I/O or a slow branch
in the loop thread). To tell them apart, `gs bench` runs this probe beside the two loops, in
the same window, on the same CPUs with the same policy and priority:

- ``sender``: sends one 16-byte UDP datagram at each absolute deadline t0 + k dt, waiting with
  ``select`` as the plant does (same timer slack), so it meets the same timer and scheduler;
- ``receiver``: ``select``-waits on its socket as the autopilot does and records
  |interval between arrivals - dt| and the misses (an arrival more than one period late,
  the autopilot's definition), with no other work.

What the probe sees, the machine did; what the autopilot sees beyond it is ours. Where
`cyclictest` (Debian's rt-tests) is installed, it runs too, as the kernel timer's own floor
(wake-up latency of one thread, no network), reported beside the probe.

    python -m groundstation.bench.floor recv PORT RATE_HZ SECONDS OUT.json [--fifo PRIO]
    python -m groundstation.bench.floor send PORT RATE_HZ SECONDS [--fifo PRIO]

This module imports neither the plant nor the autopilot; the verdict rules are pure functions
(:func:`verdicts`), unit-tested.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import re
import select
import shutil
import socket
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

# How far above the probe a figure may be before it is ours (issue 19's targets): the p99
# within 50 us of the probe's, the max within 1 ms of the probe's max.
P99_MARGIN_US = 50.0
MAX_MARGIN_US = 1000.0
PROBE_BYTES = 16


# --------------------------------------------------------------------------------------------
# the probe's two loops
# --------------------------------------------------------------------------------------------
def _tighten_timer_slack() -> None:
    """As the plant does: 1 us timer slack (Linux default 50 us), best effort."""
    if not sys.platform.startswith("linux"):
        return
    with contextlib.suppress(OSError, AttributeError):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(29, 1000, 0, 0, 0)  # PR_SET_TIMERSLACK, ns


def run_sender(port: int, rate_hz: float, seconds: float) -> int:
    """Send a datagram at t0 + k/rate for `seconds`; the count sent."""
    _tighten_timer_slack()
    dt = 1.0 / rate_hz
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.connect(("127.0.0.1", port))
    payload = bytes(PROBE_BYTES)
    n = round(seconds * rate_hz)
    t0 = time.perf_counter()
    for k in range(n):
        deadline = t0 + k * dt
        while (remaining := deadline - time.perf_counter()) > 0.0:
            select.select([], [], [], remaining)  # the plant waits in select() too
        with contextlib.suppress(OSError):  # the receiver not there yet / gone: keep time
            s.send(payload)
    s.close()
    return n


def bind_receiver(port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    s.setblocking(False)
    return s


def run_receiver(port: int, rate_hz: float, seconds: float) -> dict:
    """Receive on 127.0.0.1:`port` for `seconds` (+1 s grace); the period-error summary."""
    return receive(bind_receiver(port), rate_hz, seconds)


def receive(s: socket.socket, rate_hz: float, seconds: float) -> dict:
    """Receive on a bound non-blocking socket until the sender stops (or `seconds` + 1 s);
    the period-error summary of the arrivals. Closes the socket."""
    _tighten_timer_slack()
    dt = 1.0 / rate_hz
    arrivals: list[float] = []
    end = time.perf_counter() + seconds + 1.0
    while (left := end - time.perf_counter()) > 0.0:
        ready, _, _ = select.select([s], [], [], min(left, 0.02))
        if not ready:
            if arrivals and time.perf_counter() - arrivals[-1] > 0.5 and len(arrivals) > 1:
                break  # the sender has finished
            continue
        t = time.perf_counter()
        while True:
            try:
                s.recv(64)
            except BlockingIOError:
                break
            arrivals.append(t)
    s.close()
    return period_summary(arrivals, dt)


# --------------------------------------------------------------------------------------------
# pure functions: figures, steal, verdicts
# --------------------------------------------------------------------------------------------
def nearest_rank(sorted_xs: Sequence[float], q: float) -> float:
    """The nearest-rank percentile q (0..100) of sorted values; NaN when empty."""
    if not sorted_xs:
        return math.nan
    rank = min(len(sorted_xs), max(1, math.ceil(len(sorted_xs) * q / 100.0 - 1e-9)))
    return float(sorted_xs[rank - 1])


def period_errors_us(arrivals: Sequence[float], dt_s: float) -> list[float]:
    """|interval - dt| of consecutive arrivals, us, in arrival order."""
    return [abs((b - a) - dt_s) * 1e6 for a, b in itertools.pairwise(arrivals)]


def summarize(errors_us: Sequence[float], dt_s: float) -> dict:
    """n, p50, p90, p99, p999, max of period errors (us), and the misses: intervals more than
    one period late (error > dt), the autopilot's rule."""
    errs = sorted(errors_us)
    out: dict = {"n": len(errs), "misses": sum(1 for e in errs if e > dt_s * 1e6)}
    for name, q in (("p50", 50.0), ("p90", 90.0), ("p99", 99.0), ("p999", 99.9), ("max", 100.0)):
        out[name] = round(nearest_rank(errs, q), 1)
    return out


def period_summary(arrivals: Sequence[float], dt_s: float) -> dict:
    """The summary of the arrivals, with the errors themselves (`errors_us`, 0.1 us) so that
    several windows can be pooled exactly, and the late events [[t_s, error_us], ...]: the
    arrivals more than half a period late, on the monotonic clock (the autopilot's rule)."""
    errs = period_errors_us(arrivals, dt_s)
    late = [[round(t, 6), round(e, 1)] for t, e in zip(arrivals[1:], errs, strict=True)
            if e > 0.5 * dt_s * 1e6]  # fmt: skip
    return {**summarize(errs, dt_s), "errors_us": [round(e, 1) for e in errs],
            "late_events": late}  # fmt: skip


def _late_part(t_s: float, err_us: float) -> tuple[float, float]:
    """The late part of a wait that ended at `t_s`: the last `err_us` of it."""
    return t_s - err_us * 1e-6, t_s


# A late iteration of ours is the machine's when the probe was late over at least this share
# of the same time: a 2 ms hiccup of the probe does not explain 16 ms of ours.
SHARED_FRACTION = 0.5


def attribute(ours: Sequence[Sequence[float]], probe: Sequence[Sequence[float]]) -> list[dict]:
    """Each late iteration of ours [t_s, error_us] with a verdict: "the machine's" when the
    probe was late too over at least SHARED_FRACTION of our lateness (the same stall hit
    both), else "ours". One clock in both: CLOCK_MONOTONIC (Python's perf_counter and
    monotonic on Linux)."""
    parts = sorted(_late_part(t, e) for t, e in probe)
    out = []
    for t, e in ours:
        a, b = _late_part(t, e)
        shared = sum(max(0.0, min(b, pb) - max(a, pa)) for pa, pb in parts if pa < b and pb > a)
        machine = e > 0.0 and shared >= SHARED_FRACTION * e * 1e-6
        out.append({"t_s": t, "error_us": e, "shared_us": round(shared * 1e6, 1),
                    "verdict": "the machine's" if machine else "ours"})  # fmt: skip
    return out


@dataclass(frozen=True)
class CpuTimes:
    """The /proc/stat "cpu" line: total and steal jiffies (all CPUs)."""

    total: int
    steal: int


def read_cpu_times(text: str | None = None) -> CpuTimes | None:
    """Parse /proc/stat's aggregate line (or `text`); None where there is none."""
    if text is None:
        try:
            text = Path("/proc/stat").read_text()
        except OSError:
            return None
    for line in text.splitlines():
        if line.startswith("cpu "):
            f = [int(x) for x in line.split()[1:]]
            # user nice system idle iowait irq softirq steal [guest guest_nice: inside user]
            steal = f[7] if len(f) > 7 else 0
            return CpuTimes(total=sum(f[:8]), steal=steal)
    return None


def steal_fraction(before: CpuTimes | None, after: CpuTimes | None) -> float | None:
    """The share of all CPU time the hypervisor took between two readings."""
    if before is None or after is None or after.total <= before.total:
        return None
    return (after.steal - before.steal) / (after.total - before.total)


def verdicts(
    ours: dict, probe: dict, events: Sequence[dict] | None = None, dt_s: float | None = None
) -> dict[str, dict]:
    """Per figure of the autopilot's period error, against the probe's.

    ``ours``/``probe``: {p50, p99, max, misses}. p50 and p99 are compared as statistics:
    "ours" when ours is beyond the probe's by more than the margin, else "the machine's".
    With ``events`` (ours, attributed in time by :func:`attribute`) the max and the misses are
    judged event by event: the worst late iteration is the machine's when the probe waited at
    the same time, and each miss (an iteration more than ``dt_s`` late) likewise. Without
    events, the max is compared as a statistic and the misses by count."""
    out: dict[str, dict] = {}
    for key, margin in (("p50", P99_MARGIN_US), ("p99", P99_MARGIN_US), ("max", MAX_MARGIN_US)):
        a, b = float(ours.get(key, math.nan)), float(probe.get(key, math.nan))
        if math.isnan(a) or math.isnan(b):
            continue
        out[key] = {"ours_us": a, "probe_us": b, "margin_us": margin,
                    "verdict": "ours" if a > b + margin else "the machine's"}  # fmt: skip
    if events is not None and dt_s is not None:
        if events and "max" in out:
            worst = max(events, key=lambda ev: ev["error_us"])
            out["max"].update(verdict=worst["verdict"], judged="in time", t_s=worst["t_s"])
        misses = [ev for ev in events if ev["error_us"] > dt_s * 1e6]
        n_ours = sum(1 for ev in misses if ev["verdict"] == "ours")
        n_machine = len(misses) - n_ours
        v = "none" if not misses else ("ours" if n_machine == 0 else
                                       "the machine's" if n_ours == 0 else "both")  # fmt: skip
        out["misses"] = {"ours": n_ours, "the_machines": n_machine, "probe": probe.get("misses", 0),
                         "verdict": v}  # fmt: skip
        return out
    m_ours, m_probe = int(ours.get("misses", 0)), int(probe.get("misses", 0))
    if m_ours == 0:
        v = "none"
    elif m_ours > m_probe:
        v = "ours" if m_probe == 0 else "ours (some the machine's)"
    else:
        v = "the machine's"
    out["misses"] = {"ours": m_ours, "probe": m_probe, "verdict": v}
    return out


# --------------------------------------------------------------------------------------------
# cyclictest, where installed
# --------------------------------------------------------------------------------------------
def cyclictest_path() -> str | None:
    return shutil.which("cyclictest")


def cyclictest_args(
    rate_hz: float, seconds: float, cpu: int | None, priority: int | None
) -> list[str]:
    """One thread at the loops' period, pinned and prioritised as they are, histogram to
    20 ms in 1 us bins, quiet (summary at the end)."""
    exe = cyclictest_path() or "cyclictest"
    a = [exe, "-q", "-m", "-t", "1", "-i", str(round(1e6 / rate_hz)),
         "-D", f"{max(1, round(seconds))}", "-h", "20000"]  # fmt: skip
    if cpu is not None:
        a += ["-a", str(cpu)]
    a += ["-p", str(priority)] if priority else ["--policy", "other"]
    return a


def parse_cyclictest(text: str) -> dict | None:
    """Its histogram (lines "NNNNNN CCCCCC") -> {n, p50, p99, max, overflows} of the wake-up
    latency, us; None when the output has no histogram."""
    bins: list[tuple[int, int]] = []
    overflows = 0
    max_us = None
    for line in text.splitlines():
        m = re.fullmatch(r"(\d{6})\s+(\d+)", line.strip())
        if m:
            bins.append((int(m.group(1)), int(m.group(2))))
        elif line.startswith("# Histogram Overflows:"):
            overflows = sum(int(x) for x in line.split(":")[1].split())
        elif line.startswith("# Max Latencies:"):
            vals = [int(x) for x in line.split(":")[1].split()]
            max_us = max(vals) if vals else None
    total = sum(c for _, c in bins) + overflows
    if not bins or total == 0:
        return None

    def pct(q: float) -> float:
        rank = min(total, max(1, math.ceil(total * q / 100.0 - 1e-9)))
        seen = 0
        for us, c in bins:
            seen += c
            if seen >= rank:
                return float(us)
        return float(max_us) if max_us is not None else math.inf

    return {"n": total, "p50": pct(50.0), "p99": pct(99.0),
            "max": float(max_us) if max_us is not None else pct(100.0),
            "overflows": overflows}  # fmt: skip


def raise_to_fifo(priority: int | None) -> None:
    """SCHED_FIFO `priority` for this process from now on (best effort: not permitted, it
    stays as it is). The probe calls it after its imports, right before it measures: a probe
    started at FIFO imports at FIFO, and at the loops' own priority on their CPUs nothing
    preempts it, so its start-up stalled the plant and the autopilot for 300-450 ms (seen
    at the start of every real-time phase, attributed to us: rightly, but not our loops')."""
    if priority is None or not hasattr(os, "sched_setscheduler"):
        return
    with contextlib.suppress(PermissionError, OSError):
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))


def _main(argv: list[str]) -> int:
    priority = None
    if len(argv) >= 2 and argv[-2] == "--fifo":
        priority, argv = int(argv[-1]), argv[:-2]
    raise_to_fifo(priority)
    if len(argv) >= 4 and argv[0] == "send":
        run_sender(int(argv[1]), float(argv[2]), float(argv[3]))
        return 0
    if len(argv) >= 5 and argv[0] == "recv":
        Path(argv[4]).write_text(
            json.dumps(run_receiver(int(argv[1]), float(argv[2]), float(argv[3])))
        )
        return 0
    print(__doc__.split("\n\n")[3], file=sys.stderr)
    return 2


if __name__ == "__main__":
    raise SystemExit(_main(sys.argv[1:]))
