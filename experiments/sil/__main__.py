"""`python -m experiments.sil [--estimator truth|ekf] [--controller ft|pid|smc]`: the paper's
run through the real processes, its metrics and speed printed as JSON."""

from __future__ import annotations

import argparse
import json

from experiments.sil import HERE, run_sil, tracking_metrics


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--estimator", choices=("truth", "ekf"), default="truth")
    ap.add_argument("--controller", choices=("ft", "pid", "smc"), default="ft")
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    run = run_sil(
        params=HERE / f"paper_{a.estimator}.toml",
        rate_hz=a.rate,
        seed=a.seed,
        controller=a.controller,
    )
    m = tracking_metrics(run)
    m.update(estimator=a.estimator, controller=a.controller, rate_hz=a.rate, wall_s=run.wall_s)
    print(json.dumps(m, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
