"""The baselines' tuning, recorded: a small systematic grid on the paper's scenario, the same
plant, limits, rate and true state as the finite-time controller.

    python -m experiments.tune_baselines --out results/tuning

Objective: the RMS position error over [5, 20] s, among candidates that settle into 0.1 m, do
not diverge and do not chatter: their moment activity (mean |change of the applied u2..u4|
per period over the whole run) is at most CHATTER_FACTOR times the finite-time controller's,
so a baseline cannot win by working the actuators much harder (bang-bang transients count).
Ties go to the shorter settling time. The winners are what gains.toml ships.

PID: each loop has its closed-loop poles at -w (triple): kd = 3 w, kp = 3 w^2, ki = w^3.
SMC: a grid over the position surface slope, reaching gain, switching gain and boundary
layer; attitude loop then over its slope and reaching gain.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
from multiprocessing import Pool
from pathlib import Path
from typing import Any

from autopilot.control.params import ControlParams, PIDAxes, SMCAxes
from experiments.closed_loop import run_scenario
from experiments.metrics import compute_metrics

CHATTER_FACTOR = 5.0  # admissible moment activity: at most this times the finite-time law's


def pid_axes(w: float, i_max: float) -> PIDAxes:
    return PIDAxes(kp=(3 * w * w,) * 3, ki=(w**3,) * 3, kd=(3 * w,) * 3, i_max=(i_max,) * 3)


def evaluate(args: tuple[str, dict[str, Any]]) -> dict[str, Any]:
    kind, cand = args
    base = ControlParams()
    if kind == "pid":
        g = dataclasses.replace(
            base.pid,
            position=pid_axes(cand["w_pos"], cand["i_max_pos"]),
            attitude=pid_axes(cand["w_att"], cand["i_max_att"]),
        )
        p = dataclasses.replace(base, pid=g)
    else:
        pos = SMCAxes(
            lam=(cand["lam"],) * 3,
            k_lin=(cand["k_lin"],) * 3,
            k_sw=(cand["k_sw"],) * 3,
            phi=(cand["phi"],) * 3,
        )
        att = SMCAxes(
            lam=(cand["lam_att"],) * 3,
            k_lin=(cand["k_lin_att"],) * 3,
            k_sw=(cand["k_sw_att"],) * 3,
            phi=(cand["phi_att"],) * 3,
        )
        p = dataclasses.replace(base, smc=dataclasses.replace(base.smc, position=pos, attitude=att))
    r = run_scenario(kind, scenario="paper", params=p)
    m = compute_metrics(r)
    return {
        **cand,
        "rms_position_error_m": m["rms_position_error_m"],
        "settling_time_s": m["settling_time_s"],
        "diverged": m["diverged"],
        "chatter": m["moment_activity"],
    }


def admissible(row: dict[str, Any], chatter_max: float) -> bool:
    return (
        not row["diverged"]
        and row["settling_time_s"] is not None
        and row["rms_position_error_m"] is not None
        and row["chatter"] <= chatter_max
    )


def best(rows: list[dict[str, Any]], chatter_max: float) -> dict[str, Any] | None:
    ok = [r for r in rows if admissible(r, chatter_max)]
    return (
        min(ok, key=lambda r: (round(r["rms_position_error_m"], 5), r["settling_time_s"]))
        if ok
        else None
    )


def grid(**axes: list[Any]) -> list[dict[str, Any]]:
    keys = list(axes)
    return [dict(zip(keys, vals, strict=True)) for vals in itertools.product(*axes.values())]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="tune the PID and SMC baselines on the paper scenario")
    ap.add_argument("--out", default="results/tuning")
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    report: dict[str, Any] = {}
    ft = compute_metrics(run_scenario("ft", scenario="paper", params=ControlParams()))
    cmax = CHATTER_FACTOR * ft["moment_activity"]
    print(f"ft activity {ft['moment_activity']:.3g}: admissible up to {cmax:.3g}", flush=True)
    with Pool(a.jobs) as pool:
        # PID: position bandwidth x integral clamp x attitude bandwidth
        pid1 = grid(
            w_pos=[1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0],
            i_max_pos=[2.0, 5.0],
            w_att=[10.0, 15.0, 20.0, 30.0],
            i_max_att=[20.0],
        )
        rows = pool.map(evaluate, [("pid", c) for c in pid1])
        report["pid"] = {"grid": rows, "best": best(rows, cmax)}
        print("pid best", report["pid"]["best"], flush=True)
        # SMC: position loop with a fixed attitude loop, then the attitude loop
        att0 = {"lam_att": 20.0, "k_lin_att": 20.0, "k_sw_att": 5.0, "phi_att": 0.2}
        smc1 = grid(
            lam=[1.0, 2.0, 3.0, 4.0, 6.0],
            k_lin=[2.0, 3.0, 5.0, 8.0, 12.0],
            k_sw=[1.5, 3.0, 5.0],
            phi=[0.02, 0.05, 0.1, 0.2],
        )
        rows = pool.map(evaluate, [("smc", {**c, **att0}) for c in smc1])
        b = best(rows, cmax)
        pos = {k: b[k] for k in ("lam", "k_lin", "k_sw", "phi")} if b else {}
        smc2 = grid(
            lam_att=[10.0, 20.0, 30.0], k_lin_att=[10.0, 20.0, 40.0], k_sw_att=[5.0], phi_att=[0.2]
        )
        rows2 = pool.map(evaluate, [("smc", {**pos, **c}) for c in smc2]) if b else []
        report["smc"] = {
            "grid_position": rows,
            "grid_attitude": rows2,
            "best": best(rows + rows2, cmax),
        }
        print("smc best", report["smc"]["best"], flush=True)
    report["meta"] = {
        "objective": "rms_position_error_m over [5, 20] s",
        "admissible": "settles into 0.1 m, does not diverge, moment_activity <= chatter_max",
        "chatter_factor": CHATTER_FACTOR,
        "ft_moment_activity": ft["moment_activity"],
        "chatter_max": cmax,
        "scenario": "paper",
    }
    (out / "tuning.json").write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {out / 'tuning.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
