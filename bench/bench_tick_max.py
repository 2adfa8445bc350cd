"""What makes the max of controller_us and estimator_us: our code, or the machine?

    .venv/bin/python -m bench.bench_tick_max [--runs 3] [--steps 5000] [--top 5]

Flies the in-process pair of `bench_exchange` (the processes' own hot path, no sockets)
through both `gs bench` phases `--runs` times, with the loop's collector policy started as
the autopilot process starts it (quadsil.gcpolicy: frozen, automatic collection off, young
generations collected after the send). Each `controller.update` and `estimator.on_imu` is
timed twice: wall (perf_counter, as `gs bench` reports it) and this thread's CPU time
(thread_time: what the call itself executed; preemption by other processes is not in it,
a hypervisor's steal may be). A collection inside a timed call is caught by gc.callbacks.

The flight is the same in every run (lockstep, seeded), so a slow call that is ours (a code
path: a first call, a branch, a collection) comes back at the same tick in every run; the
machine's (preemption, an interrupt) lands on a different tick each time. Prints, per phase
and figure: the max wall and CPU us, the max after the first 100 ticks, the top ticks of
each run, how many of them recur in every run, and the collections seen inside a timed
call. Measures; asserts nothing.
"""

from __future__ import annotations

import argparse
import gc
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from bench import bench_exchange as be

EKF = Path(__file__).resolve().parents[1] / "experiments" / "sil" / "estimator_paper.toml"
WARMUP_TICKS = 100


class _Timed:
    """Wraps a bound method: per call (tick, wall us, CPU us, collections inside)."""

    def __init__(self, fn, gc_count: list[int], tick: list[int]) -> None:
        self.fn, self.gc_count, self.tick = fn, gc_count, tick
        self.calls: list[tuple[int, float, float, int]] = []

    def __call__(self, *a, **k):
        g0 = self.gc_count[0]
        c0, w0 = time.thread_time(), time.perf_counter()
        r = self.fn(*a, **k)
        w1, c1 = time.perf_counter(), time.thread_time()
        self.calls.append((self.tick[0], (w1 - w0) * 1e6, (c1 - c0) * 1e6, self.gc_count[0] - g0))
        return r


def fly(
    phase: str, params: str, steps: int, policy: bool = True
) -> dict[str, list[tuple[int, float, float, int]]]:
    gc_count = [0]
    tick = [0]

    def on_gc(ph: str, info: dict) -> None:
        if ph == "start":
            gc_count[0] += 1

    with tempfile.TemporaryDirectory() as d:
        srv, ap, cap = be.build_pair(Path(d), False, 500.0, params.format(ekf=EKF), phase)
        ctl = _Timed(ap.controller.update, gc_count, tick)
        est = _Timed(ap.estimator.on_imu, gc_count, tick)
        ap.controller.update = ctl  # type: ignore[method-assign]
        ap.estimator.on_imu = est  # type: ignore[method-assign]
        gc.callbacks.append(on_gc)
        ap.gc.enabled = policy
        ap.gc.start()  # as Autopilot.run: freeze, automatic collection off
        try:
            for k in range(steps):
                tick[0] = k
                be.step_pair(srv, ap, cap, k)
        finally:
            ap.gc.stop()
            gc.callbacks.remove(on_gc)
            ap.close()
    return {"controller_us": ctl.calls, "estimator_us": est.calls}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--steps", type=int, default=5000)
    p.add_argument("--top", type=int, default=5)
    p.add_argument(
        "--interpreter-gc",
        action="store_true",
        help="leave the collector to the interpreter (no LoopGc), for contrast",
    )
    a = p.parse_args(argv)
    print(f"load {os.getloadavg()[0]:.1f}; {a.runs} runs x {a.steps} exchanges per phase")
    for phase, params in be.HASH_PHASES:
        runs = [fly(phase, params, a.steps, not a.interpreter_gc) for _ in range(a.runs)]
        for fig in ("controller_us", "estimator_us"):
            tops, cpu_tops = [], []
            print(f"{phase} {fig}:")
            for r, res in enumerate(runs):
                calls = res[fig]
                late = [c for c in calls if c[0] >= WARMUP_TICKS]
                mw = max(calls, key=lambda c: c[1])
                mc = max(calls, key=lambda c: c[2])
                top = sorted(calls, key=lambda c: -c[1])[: a.top]
                tops.append({c[0] for c in top})
                cpu_tops.append({c[0] for c in sorted(late, key=lambda c: -c[2])[: a.top]})
                gcs = sum(1 for c in calls if c[3])
                print(f"  run {r}: n {len(calls)}, max wall {mw[1]:.0f} us (tick {mw[0]}), "
                      f"max CPU {mc[2]:.0f} us (tick {mc[0]}); after tick {WARMUP_TICKS}: "
                      f"wall {max(c[1] for c in late):.0f}, CPU {max(c[2] for c in late):.0f}; "
                      f"calls with a collection inside: {gcs}")  # fmt: skip
                print("    top ticks (tick: wall/CPU us): "
                      + ", ".join(f"{c[0]}: {c[1]:.0f}/{c[2]:.0f}" for c in top))  # fmt: skip
            common = set.intersection(*tops) if tops else set()
            cpu_common = set.intersection(*cpu_tops) if cpu_tops else set()
            print(f"  top-{a.top} ticks in every run: wall {sorted(common) or 'none'}, CPU "
                  f"(after tick {WARMUP_TICKS}) {sorted(cpu_common) or 'none'}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
