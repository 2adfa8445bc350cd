"""`python -m experiments.sil [--scenario S] [--vehicle V] [--controller C] [--estimator E]`:
a scenario file through the real processes (simplant + autopilot, lockstep over UDP), its
vehicle and [reference]; metrics and speed printed as JSON (the same metrics as
`python -m experiments.run` prints for the in-process loop)."""

from __future__ import annotations

import argparse
import json
import sys

from experiments.sil import run_scenario_sil
from simplant.config import ConfigError


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenario", default="paper", help="scenario TOML or packaged name")
    ap.add_argument("--vehicle", default=None, help="vehicle TOML or name (default: scenario's)")
    ap.add_argument("--estimator", choices=("truth", "ekf"), default="truth")
    ap.add_argument("--controller", choices=("ft", "pid", "smc", "ft_tuned"), default="ft")
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=None, help="s (default: the scenario's)")
    a = ap.parse_args(argv)
    try:
        run, m = run_scenario_sil(
            a.scenario, a.vehicle, a.controller, a.estimator, a.rate, a.seed, a.duration
        )
    except ConfigError as e:
        print(f"experiments.sil: {e}", file=sys.stderr)
        return 2
    except RuntimeError as e:
        print(f"experiments.sil: {e}", file=sys.stderr)
        return 1
    m.update(
        scenario=a.scenario,
        estimator=a.estimator,
        controller=a.controller,
        rate_hz=a.rate,
        wall_s=run.wall_s,
    )
    print(json.dumps(m, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
