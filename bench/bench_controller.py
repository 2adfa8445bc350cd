"""Cost of one controller step (median over a recorded paper run) and of the closed-loop
paper scenario (20 s at 1 kHz, in process, with logging).

    .venv/bin/python -m bench.bench_controller [--quick]

Targets (issue 3): finite-time step <= 30 us; the closed-loop paper run < 2 s of wall time.
"""

from __future__ import annotations

import statistics
import sys
import time

from autopilot.control import make_controller
from autopilot.trajectory import make_trajectory
from autopilot.types import VehicleState
from experiments.closed_loop import run_scenario

TARGET_FT_US = 30.0
TARGET_RUN_S = 2.0


def step_costs(n_steps: int = 20000) -> dict[str, float]:
    """Median microseconds per update() for each controller, on the states of an FT run."""
    rec = run_scenario("ft", scenario="paper", duration_s=n_steps / 1000.0)
    traj = make_trajectory("paper")
    states = [
        VehicleState(tuple(p), tuple(v), tuple(e), tuple(w), tuple(w))
        for p, v, e, w in zip(
            rec.position_m.tolist(),
            rec.velocity_mps.tolist(),
            rec.euler_rad.tolist(),
            rec.euler_rate_radps.tolist(),
            strict=True,
        )
    ]
    refs = [traj.sample(t) for t in rec.t_s.tolist()]
    out = {}
    clock = time.perf_counter_ns
    for name in ("ft", "pid", "smc"):
        c = make_controller(name)
        c.reset()
        upd = c.update
        samples = []
        for k, (s, r) in enumerate(zip(states, refs, strict=True)):
            t0 = clock()
            upd(k * 0.001, s, r, 0.001)
            samples.append(clock() - t0)
        out[name] = statistics.median(samples) / 1000.0
    return out


def run_costs() -> dict[str, float]:
    return {name: run_scenario(name, scenario="paper").wall_s for name in ("ft", "pid", "smc")}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    quick = "--quick" in argv
    steps = step_costs(2000 if quick else 20000)
    print("controller step, median [us]:")
    for name, us in steps.items():
        note = (
            f"  (target <= {TARGET_FT_US:g} us: {'ok' if us <= TARGET_FT_US else 'MISSED'})"
            if name == "ft"
            else ""
        )
        print(f"  {name:4s} {us:7.2f}{note}")
    if not quick:
        runs = run_costs()
        print("closed-loop paper scenario, 20 s at 1 kHz, wall [s] (plant + controller + logging):")
        for name, s in runs.items():
            note = f"  (target < {TARGET_RUN_S:g} s: {'ok' if s < TARGET_RUN_S else 'MISSED'})"
            print(f"  {name:4s} {s:7.3f}{note}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
