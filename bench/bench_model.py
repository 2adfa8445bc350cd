"""Cost of the plant's hot path: one RK4 step, one Plant.step, one sensor sample.

    .venv/bin/python -m bench.bench_model [--quick]

Target (issue 2): one RK4 step of the paper model in 20 us or less.
"""

from __future__ import annotations

import sys
import timeit

import numpy as np

from simplant import model
from simplant.config import Scenario, VehicleParams
from simplant.disturbances import make_disturbance
from simplant.plant import Plant

TARGET_RK4_US = 20.0


def _best_us(fn, number: int, repeat: int = 5) -> float:
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def measure(number: int = 20000) -> dict[str, float]:
    """Best-of-5 microseconds per call of each hot-path operation."""
    sc = Scenario()
    s = (2.0, 1.0, -0.5, 0.1, 0.2, -0.3, 0.1, -0.05, 1.0, 0.2, 0.1, -0.1)
    u = (8.0, 0.1, -0.1, 0.05)
    out: dict[str, float] = {}
    for kin in ("paper", "rigid_body"):
        p = model.make_params(VehicleParams(kinematics=kin), sc.uncertainty)
        f = model.derivative_fn(p)
        for dist_name in ("paper", "off", "gust"):
            d = make_disturbance(
                Scenario(disturbance=sc.disturbance.__class__(model=dist_name)).disturbance,
                np.random.default_rng(0),
            )
            out[f"rk4 {kin:<10} dist={dist_name:<5}"] = _best_us(
                lambda f=f, p=p, d=d: model.rk4_step(f, s, u, p, 0.1, 0.001, d), number
            )
        out[f"derivative {kin}"] = _best_us(
            lambda f=f, p=p: f(s, u, p, (0.1, 0.1, 0.1), (0.4, 0.4, 0.4)), number
        )
    plant = Plant(scenario=sc, seed=0)
    out["Plant.step 1 ms (1 substep + state)"] = _best_us(lambda: plant.step(u, 0.001), number // 4)
    plant.reset()
    out["Plant.step 4 ms (4 substeps + state)"] = _best_us(
        lambda: plant.step(u, 0.004), number // 10
    )
    out["Plant.sample_sensors"] = _best_us(plant.sample_sensors, number // 4)
    hover = Plant.from_files(scenario="hover")
    out["Plant.step 4 ms on the ground"] = _best_us(
        lambda: hover.step((1.0, 0.0, 0.0, 0.0), 0.004), number // 10
    )
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    res = measure(2000 if "--quick" in argv else 20000)
    width = max(map(len, res))
    for name, us in res.items():
        print(f"{name:<{width}}  {us:8.2f} us")
    rk4 = res["rk4 paper      dist=paper"]
    verdict = "OK" if rk4 <= TARGET_RK4_US else "OVER TARGET"
    print(
        f"one RK4 step of the paper model: {rk4:.2f} us (target <= {TARGET_RK4_US:g} us) {verdict}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
