"""Latency and jitter of the real processes (issue 7): a thin wrapper over `gs bench`, plus
the wake-up strategy comparison.

    .venv/bin/python -m bench.bench_realtime [gs bench options...]
        = gs bench [--rate 500] [--duration 60] [--lockstep] [--plant-cpu N]
          [--autopilot-cpu N] [--priority P] [--no-rt] [--no-zenoh] [--soak] [--json FILE]
    .venv/bin/python -m bench.bench_realtime --wakeup [--rate 500] [--duration 45]
        [--rounds 3] [--priority 50]

The benchmark itself lives in the ground station (`groundstation/bench.py`), so an installed
`gs` has it; docs/timing.md describes both. `--wakeup` compares, in this one process, the ways
a real-time loop can wake at absolute deadlines (the plant's choice); it imports simplant's
timer-slack helper and the autopilot's histograms, which gs must not.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import select
import subprocess
import sys
import time

from autopilot.timing import TimingStat

# --------------------------------------------------------------------------------------------
# the wake-up strategy of a real-time loop (which one the plant should use)
# --------------------------------------------------------------------------------------------
WAKEUP_STRATEGIES = ("select", "spin", "timerfd")


def _timerfd():
    """A CLOCK_MONOTONIC timerfd via libc (os.timerfd_create arrived in Python 3.13)."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    fd = libc.timerfd_create(1, os.O_NONBLOCK)  # CLOCK_MONOTONIC
    if fd < 0:
        raise OSError(ctypes.get_errno(), "timerfd_create")

    class Timespec(ctypes.Structure):
        _fields_ = (("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long))

    class Itimerspec(ctypes.Structure):
        _fields_ = (("it_interval", Timespec), ("it_value", Timespec))

    def arm(deadline_s: float) -> None:
        sec = int(deadline_s)
        spec = Itimerspec(Timespec(0, 0), Timespec(sec, int((deadline_s - sec) * 1e9)))
        if libc.timerfd_settime(fd, 1, ctypes.byref(spec), None) != 0:  # TFD_TIMER_ABSTIME
            raise OSError(ctypes.get_errno(), "timerfd_settime")

    return fd, arm


def wakeup_lateness(
    strategy: str, rate_hz: float, seconds: float, spin_s: float = 200e-6
) -> dict[str, float]:
    """Wake at absolute deadlines t0 + k / rate for `seconds`, as the plant's real-time loop
    does; lateness (wake-up minus deadline, us) and the CPU the waiting cost (% of a core).

    select: one select() with the remaining time as timeout (what simplant does);
    spin: select() until `spin_s` before the deadline, then a busy loop on the clock;
    timerfd: an absolute CLOCK_MONOTONIC timerfd, select() on it."""
    from simplant.hil import _tighten_timer_slack

    _tighten_timer_slack()
    clock = time.monotonic  # CLOCK_MONOTONIC, as timerfd's
    dt = 1.0 / rate_hz
    stat = TimingStat()
    fd, arm = _timerfd() if strategy == "timerfd" else (None, None)
    cpu0 = time.thread_time()
    t0 = clock() + 0.01
    n = int(seconds * rate_hz)
    try:
        for k in range(1, n + 1):
            deadline = t0 + k * dt
            if strategy == "select":
                while (rem := deadline - clock()) > 0.0:
                    select.select([], [], [], rem)
            elif strategy == "spin":
                rem = deadline - spin_s - clock()
                if rem > 0.0:
                    select.select([], [], [], rem)
                while clock() < deadline:
                    pass
            elif strategy == "timerfd":
                arm(deadline)
                while clock() < deadline:
                    select.select([fd], [], [], dt)
                    with contextlib.suppress(BlockingIOError):
                        os.read(fd, 8)
            else:
                raise ValueError(f"unknown strategy {strategy!r} (known: {WAKEUP_STRATEGIES})")
            stat.add((clock() - deadline) * 1e6)
    finally:
        if fd is not None:
            os.close(fd)
    out = {k: round(v, 1) for k, v in stat.run_summary().items() if k != "n"}
    out["n"] = stat.count
    out["cpu_percent"] = round(100.0 * (time.thread_time() - cpu0) / (n * dt), 1)
    return out


def compare_wakeups(rate_hz: float, seconds: float, rounds: int, priority: int | None) -> dict:
    """Each strategy `rounds` times, interleaved so the machine's load hits them alike."""
    if priority is not None:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    res: dict[str, list[dict]] = {s: [] for s in WAKEUP_STRATEGIES}
    for _ in range(rounds):
        for s in WAKEUP_STRATEGIES:
            res[s].append(wakeup_lateness(s, rate_hz, seconds))
    return {
        "rate_hz": rate_hz,
        "seconds_each": seconds,
        "rounds": rounds,
        "policy": f"SCHED_FIFO {priority}" if priority is not None else "SCHED_OTHER",
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "results": res,
    }


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if "--wakeup" not in args:
        env = dict(os.environ, MAVLINK20="1")
        return subprocess.call([sys.executable, "-m", "groundstation", "bench", *args], env=env)
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--wakeup", action="store_true", help="compare the wake-up strategies")
    ap.add_argument("--rate", type=float, default=500.0, help="deadline rate, Hz")
    ap.add_argument("--duration", type=float, default=45.0, help="seconds, over everything")
    ap.add_argument("--rounds", type=int, default=3, help="rounds per strategy")
    ap.add_argument("--priority", type=int, help="SCHED_FIFO priority of this process")
    a = ap.parse_args(args)
    each = a.duration / (a.rounds * len(WAKEUP_STRATEGIES))
    print(json.dumps(compare_wakeups(a.rate, each, a.rounds, a.priority), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
