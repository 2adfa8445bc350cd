"""One closed-loop run from files: time series (npz), metrics.json and figures.

    python -m experiments.run --controller ft --scenario scenarios/step_hover.toml --out r1
    python -m experiments.run --scenario gust --trajectory circle --traj-param radius_m=1.5

The scenario's vehicle and [reference] unless --vehicle / --trajectory say otherwise; the
controller's limits are the vehicle's (as an operator sets QS_U1_MAX, QS_MOM_MAX). The same
run through the processes: `python -m experiments.sil --scenario ...` (same metrics).
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
from pathlib import Path

from experiments import figures
from experiments.closed_loop import run_scenario, save_npz
from experiments.metrics import compute_metrics
from simplant.config import ConfigError


def _kv(items: list[str]) -> dict:
    out = {}
    for it in items:
        k, _, v = it.partition("=")
        try:
            out[k] = ast.literal_eval(v)
        except (ValueError, SyntaxError):
            out[k] = v
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="ft", choices=("ft", "pid", "smc", "ft_tuned"))
    ap.add_argument(
        "--scenario", default=None, help="scenario TOML or packaged name (default: paper)"
    )
    ap.add_argument("--vehicle", default=None, help="vehicle TOML (default: the scenario's)")
    ap.add_argument("--params", default=None, help="controller gains TOML (default: gains.toml)")
    ap.add_argument("--trajectory", default=None, help="default: the scenario's [reference]")
    ap.add_argument("--traj-param", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--duration", type=float, default=None, help="s (default: the scenario's)")
    ap.add_argument("--rate", type=float, default=1000.0, help="control rate, Hz")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="results/run")
    a = ap.parse_args(argv)
    try:
        return _run(a)
    except ConfigError as e:
        print(f"experiments.run: {e}", file=sys.stderr)
        return 2


def _run(a: argparse.Namespace) -> int:
    res = run_scenario(
        a.controller,
        scenario=a.scenario,
        vehicle=a.vehicle,
        trajectory=a.trajectory,
        duration_s=a.duration,
        rate_hz=a.rate,
        params_path=a.params,
        seed=a.seed,
        trajectory_params=_kv(a.traj_param),
    )
    out = Path(a.out)
    save_npz(res, out / f"{a.controller}.npz")
    m = compute_metrics(res, res.meta["thrust_max_n"], res.meta["moment_max"])
    (out / "metrics.json").write_text(
        json.dumps({a.controller: m, "meta": res.meta}, indent=2) + "\n"
    )
    figures.all_figures({a.controller: res}, out)
    keys = (
        "rms_position_error_m",
        "max_position_error_m",
        "settling_time_s",
        "max_tilt_deg",
        "altitude_loss_m",
        "thrust_saturated_fraction",
        "max_applied_thrust_n",
        "diverged",
    )
    print(json.dumps({k: m[k] for k in keys} | {"scenario": res.meta["scenario"]}, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
