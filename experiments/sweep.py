"""`make sweep`: every controller over N seeded random scenarios, in parallel on dask.

    python -m experiments.sweep [--ranges experiments/sweep_ranges.toml] [--n N]
        [--scheduler tcp://host:8786] [--workers W] --out results/sweep

Scenario i is drawn from the ranges file with seed (seed, i) -- the same N scenarios for every
controller, so the comparison is paired. Each run is the in-process closed loop
(experiments.closed_loop) at the file's rate on the true state, the fair fight's limits
(experiments.tuning.fair_params: 45 deg tilt limit) and the vehicle's thrust/moment limits.
Writes results/sweep/{summary.json, runs.json, boxplots.png}: per controller the median, p90
and max of the RMS position error over [5, 20] s and of the max tilt, the fraction diverged,
and the runs that failed (a worker died every time it tried, or the run raised).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadsil.tomlconfig import ConfigError, from_dict, read_toml, spec

DEFAULT_RANGES = Path(__file__).with_name("sweep_ranges.toml")
Range = tuple[float, float]
REFERENCES = ("paper", "circle", "figure8", "hover")


def _r(unit: str, doc: str) -> dict:
    return spec(unit=unit, doc=doc)


@dataclass(frozen=True)
class Ranges:
    force_amplitude_mps2: Range = field(default=(0.0, 2.0), metadata=_r("m/s^2", "D_t amplitude"))
    force_omega_radps: Range = field(default=(0.3, 2.0), metadata=_r("rad/s", "D_t frequency"))
    torque_amplitude_radps2: Range = field(default=(0.0, 6.0), metadata=_r("rad/s^2", "D_tau"))
    torque_omega_radps: Range = field(default=(0.3, 3.0), metadata=_r("rad/s", "D_tau freq."))
    phase_rad: Range = field(default=(0.0, 2 * math.pi), metadata=_r("rad", "phases"))
    mass_kg: Range = field(default=(0.72, 0.88), metadata=_r("kg", "plant mass"))
    inertia_scale: Range = field(default=(0.8, 1.4), metadata=_r("", "plant J / nominal J"))
    initial_offset_m: Range = field(default=(0.0, 2.0), metadata=_r("m", "start offset"))

    def validate(self) -> None:
        for f in dataclasses.fields(self):
            lo, hi = getattr(self, f.name)
            if lo > hi:
                raise ValueError(f"{f.name}: inverted range [{lo:g}, {hi:g}] (low above high)")
        if self.mass_kg[0] <= 0.0 or self.inertia_scale[0] <= 0.0:
            raise ValueError("mass_kg, inertia_scale: must be positive")
        if min(self.force_omega_radps[0], self.torque_omega_radps[0], 0.0) < 0.0:
            raise ValueError("force_omega_radps, torque_omega_radps: must be >= 0")


@dataclass(frozen=True)
class SweepConfig:
    n: int = field(default=40, metadata=spec(min=1, max=100000, doc="scenarios"))
    seed: int = field(default=0, metadata=spec(min=0))
    duration_s: float = field(default=20.0, metadata=spec(min=5.0, max=600.0, unit="s"))
    rate_hz: float = field(default=1000.0, metadata=spec(min=50.0, max=10000.0, unit="Hz"))
    physics_rate_hz: float = field(
        default=1000.0, metadata=spec(min=50.0, max=100000.0, unit="Hz", doc="plant RK4 rate")
    )
    controllers: tuple[str, ...] = ("ft", "ft_tuned", "pid", "smc")
    references: tuple[str, ...] = REFERENCES
    ranges: Ranges = field(default_factory=Ranges)

    def validate(self) -> None:
        from autopilot.control.registry import CONTROLLER_NAMES

        if not self.controllers:
            raise ValueError("controllers: empty list")
        bad = [c for c in self.controllers if c not in CONTROLLER_NAMES]
        if bad:
            raise ValueError(f"controllers: unknown {bad} (known: {list(CONTROLLER_NAMES)})")
        if not self.references:
            raise ValueError("references: empty list")
        bad = [r for r in self.references if r not in REFERENCES]
        if bad:
            raise ValueError(f"references: unknown {bad} (known: {list(REFERENCES)})")


def load_config(path: str | Path = DEFAULT_RANGES) -> SweepConfig:
    """The ranges file -> SweepConfig; ConfigError('file: key: problem') when wrong. A range
    must be two numbers [low, high]: an empty list or low above high is refused."""
    data = read_toml(path)
    for k, v in (data.get("ranges") or {}).items():
        if isinstance(v, list) and len(v) != 2:
            what = "empty range []" if not v else f"{len(v)} values"
            raise ConfigError(str(path), f"ranges.{k}", f"{what}: expected [low, high]")
    return from_dict(SweepConfig, data, source=str(path))


# --- drawing the scenarios ----------------------------------------------------------------
def draw(cfg: SweepConfig, i: int) -> dict[str, Any]:
    """Scenario i as a plain (JSON) dict, from its own seed (cfg.seed, i)."""
    rng = np.random.default_rng([cfg.seed, i])
    r = cfg.ranges

    def u(rg: Range, n: int = 3) -> list[float]:
        return [float(x) for x in rng.uniform(rg[0], rg[1], n)]

    ref = cfg.references[int(rng.integers(len(cfg.references)))]
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction) or 1.0
    return {
        "index": i,
        "seed": [cfg.seed, i],
        "reference": ref,
        "force_amplitude_mps2": u(r.force_amplitude_mps2),
        "force_omega_radps": u(r.force_omega_radps),
        "force_phase_rad": u(r.phase_rad),
        "torque_amplitude_radps2": u(r.torque_amplitude_radps2),
        "torque_omega_radps": u(r.torque_omega_radps),
        "torque_phase_rad": u(r.phase_rad),
        "mass_kg": u(r.mass_kg, 1)[0],
        "inertia_scale": u(r.inertia_scale, 1)[0],
        "initial_offset_m": [float(x) for x in u(r.initial_offset_m, 1)[0] * direction],
    }


_REF_PARAMS: dict[str, dict[str, Any]] = {
    "paper": {},
    "circle": {"radius_m": 1.5, "omega_radps": 0.6, "center_m": (0.0, 0.0, 1.0)},
    "figure8": {"a_m": 2.0, "b_m": 2.0, "omega_radps": 0.6, "center_m": (0.0, 0.0, 1.0)},
    "hover": {"position_m": (0.0, 0.0, 1.0)},
}


def build(sample: dict[str, Any], duration_s: float, physics_rate_hz: float = 1000.0):
    """(Scenario, VehicleParams, trajectory) of a drawn sample."""
    from autopilot.trajectory import make_trajectory
    from simplant.config import DisturbanceParams, InitialState, Scenario, VehicleParams

    traj = make_trajectory(sample["reference"], **_REF_PARAMS[sample["reference"]])
    p0 = traj.sample(0.0).position_m
    start = tuple(p0[k] + sample["initial_offset_m"][k] for k in range(3))
    dist = DisturbanceParams(
        model="paper",
        **{
            k: tuple(sample[k])
            for k in (
                "force_amplitude_mps2",
                "force_omega_radps",
                "force_phase_rad",
                "torque_amplitude_radps2",
                "torque_omega_radps",
                "torque_phase_rad",
            )
        },
    )
    sc = Scenario(
        name=f"sweep_{sample['index']}",
        duration_s=duration_s,
        physics_rate_hz=physics_rate_hz,
        initial=InitialState(position_m=start),  # type: ignore[arg-type]
        disturbance=dist,
    )
    nominal = VehicleParams()
    veh = dataclasses.replace(
        nominal,
        name=f"sweep_{sample['index']}",
        mass_kg=sample["mass_kg"],
        inertia_kgm2=tuple(sample["inertia_scale"] * j for j in nominal.inertia_kgm2),
    )
    return sc, veh, traj


def run_one(task: dict[str, Any]) -> dict[str, Any]:
    """One (controller, sample) run on a worker -> its metrics."""
    from autopilot.control.params import load_params
    from autopilot.control.registry import make_controller
    from experiments.closed_loop import operator_limits, run_closed_loop
    from experiments.metrics import compute_metrics
    from experiments.tuning import fair_params
    from simplant.plant import Plant

    sc, veh, traj = build(task["sample"], task["duration_s"], task["physics_rate_hz"])
    params = operator_limits(fair_params(load_params(task.get("params_path"))), veh)
    ctrl = make_controller(task["controller"], params=params)
    plant = Plant(veh, sc, seed=task["sample"]["index"], physics_rate_hz=None)
    res = run_closed_loop(
        ctrl, plant, traj, sc.duration_s, 1.0 / task["rate_hz"], record_internals=False
    )
    m = compute_metrics(res, veh.thrust_max_n, veh.moment_max)
    keep = (
        "rms_position_error_m",
        "max_position_error_m",
        "settling_time_s",
        "max_tilt_deg",
        "altitude_loss_m",
        "thrust_saturated_fraction",
        "diverged",
    )
    return {k: m[k] for k in keep} | {"wall_s": res.wall_s}


def _stats(values: list[float | None]) -> dict[str, float | None]:
    v = np.array([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if not v.size:
        return {"median": None, "p90": None, "max": None, "n": 0}
    return {
        "median": float(np.median(v)),
        "p90": float(np.percentile(v, 90)),
        "max": float(np.max(v)),
        "n": int(v.size),
    }


def summarise(cfg: SweepConfig, tasks: list[dict], results: list, failures: list) -> dict:
    """Per controller: median/p90/max of RMS error and max tilt, fraction diverged, failures."""
    out: dict[str, Any] = {}
    for c in cfg.controllers:
        rows = [r for t, r in zip(tasks, results, strict=True) if t["controller"] == c]
        done = [r for r in rows if r is not None]
        failed = [
            {"scenario": f.task["sample"]["index"], "reason": f.reason}
            for f in failures
            if f.task["controller"] == c
        ]
        out[c] = {
            "runs": len(rows),
            "completed": len(done),
            "rms_position_error_m": _stats([r["rms_position_error_m"] for r in done]),
            "max_tilt_deg": _stats([r["max_tilt_deg"] for r in done]),
            "thrust_saturated_fraction": _stats([r["thrust_saturated_fraction"] for r in done]),
            "altitude_loss_m": _stats([r["altitude_loss_m"] for r in done]),
            "diverged_fraction": (
                float(np.mean([bool(r["diverged"]) for r in done])) if done else None
            ),
            "failed": failed,
        }
    return out


def boxplots(cfg: SweepConfig, tasks: list[dict], results: list, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.tuning import BOUNDS

    fig, axes = plt.subplots(1, 4, figsize=(16, 4.4))
    b = BOUNDS
    metrics = (
        # key, title, scale, log axis, the tuning's admissibility bound (scaled) or None
        ("rms_position_error_m", f"RMS position error [5, {cfg.duration_s:g}] s [cm]", 100.0,
         True, None),
        ("max_tilt_deg", "max tilt [deg]", 1.0, False, b.max_tilt_deg),
        ("thrust_saturated_fraction", "thrust saturated [% of periods]", 100.0, False,
         100.0 * b.max_thrust_saturated_fraction),
        # symlog: the runs that fall away (metres) beside the bounded ones (centimetres)
        ("altitude_loss_m", "altitude loss below the reference [m] (symlog)", 1.0, "symlog",
         b.max_altitude_loss_m),
    )  # fmt: skip
    ticks = []
    for c in cfg.controllers:
        rows = [r for t, r in zip(tasks, results, strict=True) if t["controller"] == c and r]
        div = sum(1 for r in rows if r["diverged"])
        ticks.append(f"{c}\n{div}/{len(rows)} diverged")
    for ax, (key, label, scale, log, bound) in zip(axes, metrics, strict=True):
        data = []
        for c in cfg.controllers:
            v = [
                scale * r[key]
                for t, r in zip(tasks, results, strict=True)
                if t["controller"] == c and r is not None and r[key] is not None
            ]
            data.append([x for x in v if math.isfinite(x)] or [math.nan])
        # whiskers at min and max for every panel: no run is hidden as an "outlier"
        ax.boxplot(data, whis=(0, 100))
        ax.set_xticks(range(1, len(cfg.controllers) + 1), ticks, fontsize=8)
        ax.set_title(label, fontsize=10)
        if log == "symlog":
            ax.set_yscale("symlog", linthresh=0.1)
            ax.set_ylim(bottom=0.0)
        elif log:
            ax.set_yscale("log")
        if bound is not None:
            ax.axhline(bound, color="r", ls=":", lw=1, label=f"tuning bound {bound:g}")
            ax.legend(fontsize=8, loc="upper left")
        ax.grid(alpha=0.3, which="both" if log else "major")
    fig.suptitle(
        f"{cfg.n} random scenarios per controller (seed {cfg.seed}, {cfg.rate_hz:g} Hz, "
        f"{cfg.duration_s:g} s, true state); boxes: quartiles and median, whiskers: min and max",
        fontsize=11,
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _previous(out: Path, cfg: SweepConfig) -> tuple[list[dict], list, list, tuple[str, ...]]:
    """(tasks, results, failures, controllers) of an earlier sweep in `out` with the same
    scenarios (n, seed, rate, duration, ranges), to add controllers to it (--append)."""
    from experiments.parallel import TaskFailure

    old = json.loads((out / "summary.json").read_text())
    meta = old["meta"]
    now = (cfg.n, cfg.seed, cfg.rate_hz, cfg.duration_s, dataclasses.asdict(cfg.ranges))
    same = [meta["n"], meta["seed"], meta["rate_hz"], meta["duration_s"], meta["ranges"]] == (
        json.loads(json.dumps(now))  # as stored: tuples are lists in JSON
    )
    if not same:
        raise ConfigError(str(out / "summary.json"), "meta", "--append: another sweep's scenarios")
    runs = json.loads((out / "runs.json").read_text())
    tasks = [{"controller": r["controller"], "sample": r["sample"]} for r in runs]
    failures = [
        TaskFailure(-1, {"controller": c, "sample": {"index": f["scenario"]}}, f["reason"])
        for c, v in old.items()
        if c != "meta"
        for f in v["failed"]
    ]
    ctrls = tuple(c for c in old if c != "meta")
    return tasks, [r["metrics"] for r in runs], failures, ctrls


def run_sweep(
    cfg: SweepConfig,
    client: Any,
    out: Path | None = None,
    fn: Any = run_one,
    append: bool = False,
) -> dict[str, Any]:
    """The sweep on `client`; writes summary.json, runs.json and boxplots.png into `out`.
    `append`: add cfg.controllers to the sweep already in `out` (same scenarios)."""
    from experiments.parallel import progress_printer, run_tasks

    prev: tuple[list[dict], list, list, tuple[str, ...]] = ([], [], [], ())
    if append and out is not None and (out / "summary.json").exists():
        prev = _previous(out, cfg)
        cfg = dataclasses.replace(
            cfg, controllers=tuple(c for c in cfg.controllers if c not in prev[3])
        )

    samples = [draw(cfg, i) for i in range(cfg.n)]
    tasks = [
        {
            "controller": c,
            "sample": s,
            "duration_s": cfg.duration_s,
            "rate_hz": cfg.rate_hz,
            "physics_rate_hz": cfg.physics_rate_hz,
        }
        for s in samples
        for c in cfg.controllers
    ]
    t0 = time.perf_counter()
    results, failures = run_tasks(client, fn, tasks, progress_printer(len(tasks), 25))
    if prev[3]:
        tasks, results = prev[0] + tasks, prev[1] + results
        failures = prev[2] + failures
        cfg = dataclasses.replace(cfg, controllers=prev[3] + cfg.controllers)
    summary = summarise(cfg, tasks, results, failures)
    summary["meta"] = {
        "n": cfg.n,
        "seed": cfg.seed,
        "rate_hz": cfg.rate_hz,
        "physics_rate_hz": cfg.physics_rate_hz,
        "duration_s": cfg.duration_s,
        "ranges": dataclasses.asdict(cfg.ranges),
        "references": list(cfg.references),
        "failed_runs": len(failures),
        "wall_s": time.perf_counter() - t0,
        "state": "true state",
    }
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        runs = [
            {"controller": t["controller"], "sample": t["sample"], "metrics": r}
            for t, r in zip(tasks, results, strict=True)
        ]
        (out / "runs.json").write_text(json.dumps(runs) + "\n")
        boxplots(cfg, tasks, results, out / "boxplots.png")
    return summary


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ranges", default=str(DEFAULT_RANGES), help="ranges TOML")
    ap.add_argument("--n", type=int, default=None, help="scenarios (default: the file's)")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--scheduler", default=None, help="dask scheduler, e.g. tcp://host:8786")
    ap.add_argument("--workers", type=int, default=None, help="local cluster worker processes")
    ap.add_argument("--connect-timeout", type=float, default=10.0, help="s, with --scheduler")
    ap.add_argument("--out", default="results/sweep")
    ap.add_argument("--controllers", default=None, help="comma list (default: the file's)")
    ap.add_argument(
        "--append", action="store_true", help="add the controllers to the sweep in --out"
    )
    a = ap.parse_args(argv)
    from experiments.parallel import SchedulerUnreachable, open_client

    try:
        cfg = load_config(a.ranges)
        if a.n is not None:
            if a.n < 1:
                raise ConfigError("--n", "n", f"must be >= 1, got {a.n}")
            cfg = dataclasses.replace(cfg, n=a.n)
        if a.seed is not None:
            cfg = dataclasses.replace(cfg, seed=a.seed)
        if a.controllers:
            cfg = dataclasses.replace(cfg, controllers=tuple(a.controllers.split(",")))
            try:
                cfg.validate()
            except ValueError as e:
                raise ConfigError("--controllers", "controllers", str(e)) from None
    except ConfigError as e:
        print(f"sweep: {e}", file=sys.stderr)
        return 2
    try:
        with open_client(a.scheduler, a.workers, connect_timeout_s=a.connect_timeout) as client:
            s = run_sweep(cfg, client, Path(a.out), append=a.append)
    except SchedulerUnreachable as e:
        print(f"sweep: {e}", file=sys.stderr)
        return 2
    for c in (k for k in s if k != "meta"):
        r, t = s[c]["rms_position_error_m"], s[c]["max_tilt_deg"]
        f = lambda v, k=1.0: "n/a" if v is None else f"{v * k:.2f}"  # noqa: E731
        print(
            f"{c:9s} rms median {f(r['median'], 100)} p90 {f(r['p90'], 100)} max {f(r['max'], 100)}"
            f" cm | tilt median {f(t['median'])} max {f(t['max'])} deg | diverged "
            f"{s[c]['diverged_fraction']} | failed {len(s[c]['failed'])}"
        )
    print(f"wrote {a.out}/summary.json, boxplots.png ({s['meta']['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
