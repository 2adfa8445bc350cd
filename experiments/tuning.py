"""One set of tuning rules for the three controllers, trained on some scenarios, reported on
others:

    python -m experiments.tuning --budget 25 --out results/tuning [--scheduler tcp://h:8786]

The rules, the same for FT (its gains, not the paper's structure), PID and SMC:
- search: `budget` candidates per controller, the incumbent (the paper's FT table, the former
  PID/SMC gains) first, then a scrambled Sobol sequence over the controller's box (log scale)
  for 2/3 of the rest, then Gaussian steps around the best admissible one so far; seeded.
- plant, rate (500 Hz control and RK4), true state and limits identical for all
  (`fair_params`: the vehicle's thrust/moment limits and a 45 deg tilt limit, PX4's
  MPC_TILTMAX_AIR default).
- admissible (`Bounds`, on EVERY training scenario): not diverged, max tilt <= 45 deg, thrust
  saturated <= 10 % of periods, altitude loss (the most the vehicle falls below its reference
  height, beyond the gap it started with) <= 0.5 m, moment activity <= 5x the paper-gain
  FT's on the same scenario (no winning by bang-bang or chattering).
- objective: the mean over the training scenarios of the RMS position error over [5, T] s
  (T = --duration, 12 s).
Training set TRAIN, held-out set HELDOUT (other disturbances, a heavier vehicle on raised
limits, 40 % more inertia, other references); the held-out runs use nothing the search saw.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.control.params import ControlParams, FiniteTimeGains, PIDAxes, SMCAxes, load_params

TRAIN = ("paper", "train_gust_circle", "train_heavier_hover")
HELDOUT = ("strong_disturbance", "heavy", "step_hover", "inertia_figure8")
TILT_LIMIT_DEG = 45.0  # PX4's MPC_TILTMAX_AIR default: commanded AND the admissibility bound
# The search flies at 500 Hz (control and RK4): half the cost of the study's 1 kHz on a
# shared 2-core machine, the same for every controller; the results are re-measured at 1 kHz.
RATE_HZ = 500.0


@dataclass(frozen=True)
class Bounds:
    """What a run must stay within to count (docs/controller.md, "Tuning rules")."""

    max_tilt_deg: float = TILT_LIMIT_DEG
    max_thrust_saturated_fraction: float = 0.10
    max_altitude_loss_m: float = 0.5
    # moment activity at most this times the paper-gain FT's on the same scenario and rate
    # (activity per period depends on the rate: the reference is always measured alongside)
    moment_activity_factor: float = 5.0

    def violations(self, m: dict[str, Any], activity_ref: float | None = None) -> list[str]:
        """Why a run's metrics are not admissible ([] = admissible); `activity_ref`: the
        paper-gain FT's moment activity on the same scenario (None: not checked)."""
        out = []
        if m.get("diverged"):
            out.append("diverged")
        checks = [
            ("max_tilt_deg", self.max_tilt_deg, "tilt"),
            ("thrust_saturated_fraction", self.max_thrust_saturated_fraction, "thrust saturation"),
            ("altitude_loss_m", self.max_altitude_loss_m, "altitude loss"),
        ]
        if activity_ref is not None:
            bound = self.moment_activity_factor * activity_ref
            checks.append(("moment_activity", bound, "moment activity"))
        for key, bound, label in checks:
            v = m.get(key)
            if v is None or not math.isfinite(v) or v > bound:
                out.append(f"{label} {v if v is None else round(v, 4)} > {bound:.4g}")
        return out


BOUNDS = Bounds()


def fair_params(base: ControlParams) -> ControlParams:
    """`base` with the tilt limit every controller flies with in the fair fight."""
    return dataclasses.replace(
        base, limits=dataclasses.replace(base.limits, tilt_max_deg=TILT_LIMIT_DEG)
    )


# --- search spaces: name -> (low, high); all searched on a log scale --------------------
def _scale(v: tuple[float, ...], k: float) -> tuple[float, ...]:
    return tuple(k * x for x in v)


def _ft(base: ControlParams, c: dict[str, float]) -> ControlParams:
    paper = FiniteTimeGains()
    g = dataclasses.replace(
        base.ft,
        k1=_scale(paper.k1, c["k_pos"]),
        k2=_scale(paper.k2, c["k_pos"]),
        m1=_scale(paper.m1, c["k_att"]),
        m2=_scale(paper.m2, c["k_att"]),
        L1=_scale(paper.L1, c["k_obs_pos"]),
        L2=_scale(paper.L2, c["k_obs_att"]),
        fa1=_scale(paper.fa1, c["k_fin"]),
        fb1=_scale(paper.fb1, c["k_fin"]),
        fa2=_scale(paper.fa2, c["k_fin"]),
        fb2=_scale(paper.fb2, c["k_fin"]),
        c1=_scale(paper.c1, c["k_aux"]),
        c2=_scale(paper.c2, c["k_aux"]),
        p1=_scale(paper.p1, c["k_aux"]),
        p2=_scale(paper.p2, c["k_aux"]),
    )
    return dataclasses.replace(base, ft=g)


def pid_axes(w: float, i_max: float, a: float = 1.0) -> PIDAxes:
    """Closed-loop poles (s + w)^2 (s + a w) of a double integrator under PID:
    kd = (2 + a) w, kp = (1 + 2 a) w^2, ki = a w^3; a = 1 is the triple pole at -w."""
    return PIDAxes(
        kp=((1 + 2 * a) * w * w,) * 3, ki=(a * w**3,) * 3, kd=((2 + a) * w,) * 3,
        i_max=(i_max,) * 3,
    )  # fmt: skip


def _pid(base: ControlParams, c: dict[str, float]) -> ControlParams:
    g = dataclasses.replace(
        base.pid,
        position=pid_axes(c["w_pos"], c["i_max_pos"], c.get("a_pos", 1.0)),
        attitude=pid_axes(c["w_att"], c["i_max_att"], c.get("a_att", 1.0)),
    )
    return dataclasses.replace(base, pid=g)


def _smc(base: ControlParams, c: dict[str, float]) -> ControlParams:
    pos = SMCAxes(
        lam=(c["lam"],) * 3, k_lin=(c["k_lin"],) * 3, k_sw=(c["k_sw"],) * 3, phi=(c["phi"],) * 3
    )
    att = dataclasses.replace(
        base.smc.attitude, lam=(c["lam_att"],) * 3, k_lin=(c["k_lin_att"],) * 3
    )
    return dataclasses.replace(base, smc=dataclasses.replace(base.smc, position=pos, attitude=att))


@dataclass(frozen=True)
class Space:
    box: dict[str, tuple[float, float]]
    incumbent: dict[str, float]  # the starting gains (the paper's FT, the former baselines)
    build: Callable[[ControlParams, dict[str, float]], ControlParams]


SPACES: dict[str, Space] = {
    "ft": Space(
        {
            "k_pos": (0.5, 5.0),
            "k_att": (0.5, 3.0),
            "k_obs_pos": (0.5, 4.0),
            "k_obs_att": (0.3, 2.0),
            "k_fin": (0.2, 4.0),
            "k_aux": (0.3, 3.0),
        },
        {
            "k_pos": 1.0,
            "k_att": 1.0,
            "k_obs_pos": 1.0,
            "k_obs_att": 1.0,
            "k_fin": 1.0,
            "k_aux": 1.0,
        },
        _ft,
    ),
    "pid": Space(
        {
            # a slow position loop is the only way a linear law keeps the 2 m start of the
            # training set under 45 deg (measured: w_pos 1.5 admissible, 2.0 at 45.7 deg)
            "w_pos": (0.7, 5.0),
            "w_att": (5.0, 40.0),
            "i_max_pos": (0.5, 5.0),
            "i_max_att": (5.0, 40.0),
            # the integrator's pole relative to w: disturbance rejection without a faster
            # proportional loop (the FT gets it from its observers; a = 1: triple pole)
            "a_pos": (0.25, 8.0),
            "a_att": (0.25, 8.0),
        },
        {
            "w_pos": 5.0,
            "w_att": 15.0,
            "i_max_pos": 2.0,
            "i_max_att": 20.0,
            "a_pos": 1.0,
            "a_att": 1.0,
        },
        _pid,
    ),
    "smc": Space(
        {
            "lam": (0.5, 10.0),
            "k_lin": (0.5, 20.0),
            "k_sw": (0.3, 6.0),
            "phi": (0.01, 0.5),
            "lam_att": (5.0, 60.0),
            "k_lin_att": (5.0, 60.0),
        },
        {"lam": 6.0, "k_lin": 8.0, "k_sw": 1.5, "phi": 0.05, "lam_att": 30.0, "k_lin_att": 20.0},
        _smc,
    ),
}


def _to_unit(space: Space, c: dict[str, float]) -> np.ndarray:
    return np.array([math.log(c[k] / lo) / math.log(hi / lo) for k, (lo, hi) in space.box.items()])


def _from_unit(space: Space, u: np.ndarray) -> dict[str, float]:
    u = np.clip(u, 0.0, 1.0)
    return {
        k: float(lo * (hi / lo) ** x) for (k, (lo, hi)), x in zip(space.box.items(), u, strict=True)
    }


def global_candidates(space: Space, n: int, seed: int) -> list[dict[str, float]]:
    """n points of a scrambled Sobol sequence over the box (log scale), seeded."""
    from scipy.stats import qmc

    if n <= 0:
        return []
    with warnings.catch_warnings():  # a budget need not be a power of 2
        warnings.filterwarnings("ignore", message="The balance properties", category=UserWarning)
        pts = qmc.Sobol(d=len(space.box), scramble=True, seed=seed).random(n)
    return [_from_unit(space, p) for p in pts]


def local_candidates(
    space: Space, centre: dict[str, float], n: int, seed: int, sigma: float = 0.08
) -> list[dict[str, float]]:
    """n Gaussian steps (sigma in units of the log box) around `centre`, seeded."""
    rng = np.random.default_rng(seed)
    c = _to_unit(space, centre)
    return [_from_unit(space, c + rng.normal(0.0, sigma, c.size)) for _ in range(n)]


# --- one run (executes on a dask worker) ------------------------------------------------
def evaluate(task: dict[str, Any]) -> dict[str, Any]:
    """{controller, candidate, scenario[, params_path, duration_s]} -> the run's metrics."""
    from experiments.closed_loop import run_scenario
    from experiments.metrics import compute_metrics

    kind = task["controller"]
    base = fair_params(load_params(task.get("params_path")))
    cand = task.get("candidate")
    p = SPACES[kind].build(base, cand) if cand else base
    r = run_scenario(
        kind,
        scenario=task["scenario"],
        params=p,
        rate_hz=RATE_HZ,
        physics_rate_hz=RATE_HZ,
        duration_s=task.get("duration_s"),
        record_internals=False,
    )
    m = compute_metrics(r, r.meta["thrust_max_n"], r.meta["moment_max"])
    keep = (
        "rms_position_error_m",
        "max_position_error_m",
        "settling_time_s",
        "max_tilt_deg",
        "altitude_loss_m",
        "thrust_saturated_fraction",
        "moment_activity",
        "diverged",
    )
    return {k: m[k] for k in keep} | {"wall_s": r.wall_s}


def score(
    per_scenario: dict[str, dict[str, Any]], activity_ref: dict[str, float] | None = None
) -> tuple[bool, float, list[str]]:
    """(admissible on every scenario, objective = mean RMS, violations)."""
    why: list[str] = []
    rms = []
    for sc, m in per_scenario.items():
        ref = (activity_ref or {}).get(sc)
        why += [f"{sc}: {v}" for v in BOUNDS.violations(m, ref)]
        r = m.get("rms_position_error_m")
        rms.append(r if r is not None and math.isfinite(r) else math.inf)
    return not why, float(np.mean(rms)) if rms else math.inf, why


def _evaluate_all(client, cands: dict[str, list[dict[str, float]]], scenarios, extra) -> dict:
    from experiments.parallel import progress_printer, run_tasks

    tasks = [
        {"controller": k, "candidate": c, "scenario": s, **extra}
        for k, cl in cands.items()
        for c in cl
        for s in scenarios
    ]
    results, failures = run_tasks(client, evaluate, tasks, progress_printer(len(tasks), 20))
    out: dict[str, list[dict[str, Any]]] = {k: [] for k in cands}
    for k, cl in cands.items():
        for c in cl:
            runs = {}
            for s in scenarios:
                i = tasks.index({"controller": k, "candidate": c, "scenario": s, **extra})
                runs[s] = (
                    results[i] if results[i] is not None else {"diverged": True, "failed": True}
                )
            out[k].append({"candidate": c, "runs": runs})
    for f in failures:
        print(f"  run failed: {f.task['controller']} {f.task['scenario']}: {f.reason}", flush=True)
    return out


def best_of(rows: list[dict[str, Any]]) -> dict[str, Any] | None:
    ok = [r for r in rows if r["admissible"]]
    return min(ok, key=lambda r: r["objective"]) if ok else None


def tune(
    client,
    controllers: tuple[str, ...] = ("ft", "pid", "smc"),
    budget: int = 25,
    seed: int = 0,
    scenarios: tuple[str, ...] = TRAIN,
    params_path: str | None = None,
    duration_s: float | None = None,
) -> dict[str, Any]:
    """The search of the module docstring, on `client`; every candidate's runs recorded."""
    extra: dict[str, Any] = {}
    if params_path:
        extra["params_path"] = params_path
    if duration_s:
        extra["duration_s"] = duration_s
    n_global = max(0, (2 * (budget - 1)) // 3)
    n_local = max(0, budget - 1 - n_global)
    first = {
        k: [SPACES[k].incumbent, *global_candidates(SPACES[k], n_global, seed)] for k in controllers
    }
    if "ft" not in first:  # the paper-gain FT is every search's activity reference
        first["ft"] = [SPACES["ft"].incumbent]
    rows = _evaluate_all(client, first, scenarios, extra)
    ref_runs = rows["ft"][0]["runs"]
    activity_ref = {sc: m.get("moment_activity") for sc, m in ref_runs.items()}

    def scored(rs: list[dict[str, Any]]) -> list[dict[str, Any]]:
        for r in rs:
            r["admissible"], r["objective"], r["why"] = score(r["runs"], activity_ref)
        return rs

    for k in rows:
        scored(rows[k])
    rows = {k: rows[k] for k in controllers}
    second = {}
    for k in controllers:
        b = best_of(rows[k]) or min(rows[k], key=lambda r: (len(r["why"]), r["objective"]))
        second[k] = local_candidates(SPACES[k], b["candidate"], n_local, seed + 1)
    if n_local:
        more = _evaluate_all(client, second, scenarios, extra)
        for k in controllers:
            rows[k] += scored(more[k])
    out: dict[str, Any] = {k: {"rows": rows[k], "best": best_of(rows[k])} for k in controllers}
    out["activity_reference"] = activity_ref
    return out


def tuned_params(base: ControlParams, best: dict[str, dict[str, float]]) -> ControlParams:
    """`base` with every controller's best candidate applied (FT into [ft_tuned])."""
    p = base
    for k, c in best.items():
        built = SPACES[k].build(base, c)
        if k == "ft":
            p = dataclasses.replace(p, ft_tuned=built.ft)
        elif k == "pid":
            p = dataclasses.replace(p, pid=built.pid)
        else:
            p = dataclasses.replace(p, smc=built.smc)
    return p


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=int, default=25, help="candidates per controller")
    ap.add_argument("--duration", type=float, default=12.0, help="s per run (RMS over [5, T])")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--controllers", default="ft,pid,smc")
    ap.add_argument("--out", default="results/tuning")
    ap.add_argument("--scheduler", default=None, help="dask scheduler (default: a local cluster)")
    ap.add_argument("--workers", type=int, default=None, help="local cluster workers")
    a = ap.parse_args(argv)
    from experiments.parallel import SchedulerUnreachable, open_client

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    kinds = tuple(a.controllers.split(","))
    t0 = time.perf_counter()
    try:
        with open_client(a.scheduler, a.workers) as client:
            report = tune(client, kinds, a.budget, a.seed, duration_s=a.duration)
    except SchedulerUnreachable as e:
        print(f"tuning: {e}", file=sys.stderr)
        return 2
    report["meta"] = {
        "budget_per_controller": a.budget,
        "seed": a.seed,
        "train": list(TRAIN),
        "heldout": list(HELDOUT),
        "rate_hz": RATE_HZ,
        "state": "true state",
        "tilt_limit_deg": TILT_LIMIT_DEG,
        "bounds": dataclasses.asdict(BOUNDS),
        "duration_s": a.duration,
        "objective": f"mean over TRAIN of rms_position_error_m over [5, {a.duration:g}] s",
        "wall_s": time.perf_counter() - t0,
    }
    (out / "tuning.json").write_text(json.dumps(report, indent=2) + "\n")
    for k in kinds:
        b = report[k]["best"]
        inc = report[k]["rows"][0]
        print(
            f"{k}: incumbent admissible {inc['admissible']} obj {inc['objective'] * 100:.2f} cm"
            f" ({'; '.join(inc['why'][:3])}); best "
            + (f"{b['objective'] * 100:.2f} cm {b['candidate']}" if b else "NONE admissible"),
            flush=True,
        )
    print(f"wrote {out / 'tuning.json'} in {report['meta']['wall_s']:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
