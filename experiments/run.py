"""One closed-loop run from files: time series (npz), metrics.json and figures.

    python -m experiments.run --controller ft --scenario scenarios/gust.toml \
        --trajectory circle --traj-param radius_m=1.5 --out results/run1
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
    ap.add_argument("--controller", default="ft", choices=("ft", "pid", "smc"))
    ap.add_argument(
        "--scenario", default=None, help="scenario TOML or packaged name (default: paper)"
    )
    ap.add_argument("--vehicle", default=None, help="vehicle TOML (default: the paper's)")
    ap.add_argument("--params", default=None, help="controller gains TOML (default: gains.toml)")
    ap.add_argument("--trajectory", default="paper")
    ap.add_argument("--traj-param", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--duration", type=float, default=None, help="s (default: the scenario's)")
    ap.add_argument("--rate", type=float, default=1000.0, help="control rate, Hz")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="results/run")
    a = ap.parse_args(argv)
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
    m = compute_metrics(res)
    (out / "metrics.json").write_text(
        json.dumps({a.controller: m, "meta": res.meta}, indent=2) + "\n"
    )
    figures.all_figures({a.controller: res}, out)
    print(
        f"{a.controller}: rms {m['rms_position_error_m']} m, diverged {m['diverged']}; wrote {out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
