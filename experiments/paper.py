"""The paper's study in one command: `python -m experiments.paper --out results/paper`.

Runs the paper's scenario (scenarios/paper.toml: xi_0 = (2, 1, 0), D_t = sin t, ...) with the
finite-time controller on the paper's gains and on tuned gains, and the PID and SMC baselines
tuned by the same rules (experiments/tuning.py), all at 1 kHz on the true state with the same
limits (the vehicle's and a 45 deg tilt limit); then the same controllers on the training and
the held-out scenarios of the tuning, the sweep's summary (results/sweep/summary.json, from
`make sweep`) when it exists, and the checks (a vehicle heavier than 9 N can lift, the
ablations of the finite-time scheme, the former baselines tuned on the paper scenario alone).
Writes metrics.json, table.md, PNG figures and the time series (runs/*.npz).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

from autopilot.control.params import ControlParams, SMCAxes, load_params
from experiments import figures
from experiments.closed_loop import RunResult, run_scenario, save_npz
from experiments.metrics import compute_metrics
from experiments.tuning import (
    BOUNDS,
    HELDOUT,
    RATE_HZ,
    TILT_LIMIT_DEG,
    TRAIN,
    fair_params,
    pid_axes,
)

SCENARIO = "paper"
HEAVY_MASS_KG = 1.0  # m g = 9.81 N > 9 N: cannot even hover
HELDOUT_RATE_HZ = RATE_HZ  # the tuning's (500 Hz, control and RK4)
HELDOUT_DURATION_S = 12.0  # the tuning's run length: RMS over [5, 12] s, max over [10, 12] s
CONTROLLERS = ("ft", "ft_tuned", "pid", "smc")
TUNED_ON = {
    "ft": "the paper's table (not tuned here)",
    "ft_tuned": "tuned on " + ", ".join(TRAIN),
    "pid": "tuned on " + ", ".join(TRAIN),
    "smc": "tuned on " + ", ".join(TRAIN),
}


def ablation_params(base: ControlParams, **switches: Any) -> ControlParams:
    ab = dataclasses.replace(base.ft.ablation, **switches)
    return dataclasses.replace(base, ft=dataclasses.replace(base.ft, ablation=ab))


def former_baselines(base: ControlParams) -> dict[str, tuple[str, ControlParams]]:
    """The gains shipped before the fair fight: RMS-optimal on the paper scenario alone, no
    bound on tilt, saturation or altitude loss (flown as then: no tilt limit)."""
    pid = dataclasses.replace(base.pid, position=pid_axes(5.0, 2.0), attitude=pid_axes(15.0, 20.0))
    smc = dataclasses.replace(
        base.smc,
        position=SMCAxes(lam=(6.0,) * 3, k_lin=(8.0,) * 3, k_sw=(1.5,) * 3, phi=(0.05,) * 3),
        attitude=SMCAxes(lam=(30.0,) * 3, k_lin=(20.0,) * 3, k_sw=(5.0,) * 3, phi=(0.2,) * 3),
    )
    return {
        "pid_former": ("pid", dataclasses.replace(base, pid=pid)),
        "smc_former": ("smc", dataclasses.replace(base, smc=smc)),
    }


def tilt_params(base: ControlParams, tilt_deg: float) -> ControlParams:
    return dataclasses.replace(base, limits=dataclasses.replace(base.limits, tilt_max_deg=tilt_deg))


DEG = 57.29577951308232
ROWS = [
    # key, label, unit scale, format, better ("min" / "max" / None)
    ("rms_position_error_m", "RMS position error, t in [5, 20] s [cm]", 100.0, "{:.2f}", "min"),
    ("max_position_error_m", "max position error, t in [10, 20] s [cm]", 100.0, "{:.2f}", "min"),
    ("settling_time_s", "settling time into 0.1 m [s]", 1.0, "{:.3f}", "min"),
    ("max_tilt_deg", "max tilt [deg]", 1.0, "{:.1f}", "min"),
    ("thrust_saturated_fraction", "thrust saturated (fraction of periods)", 1.0, "{:.4f}", "min"),
    ("altitude_loss_m", "altitude loss below the reference [m]", 1.0, "{:.3f}", "min"),
    ("rms_attitude_error_rad", "RMS roll/pitch tracking error [deg]", DEG, "{:.3f}", "min"),
    (
        "moment_activity",
        "moment activity: mean abs change of applied u2..u4 per period",
        1.0,
        "{:.5f}",
        None,
    ),
    ("max_applied_thrust_n", "max applied thrust [N]", 1.0, "{:.3f}", None),
    ("max_commanded_thrust_n", "max commanded thrust [N]", 1.0, "{:.2f}", None),
    ("diverged", "diverged", None, "{}", None),
]


def _fmt(v: Any, scale: float | None, fmt: str) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, bool) or scale is None:
        return str(v)
    return fmt.format(v * scale)


def _tail(m: dict[str, Any], settle: str) -> str:
    fin = _fmt(m["final_position_error_m"], 1.0, "{:.3f}")
    sat = _fmt(m["thrust_saturated_fraction"], 1.0, "{:.3f}")
    tilt = _fmt(m["max_tilt_deg"], 1.0, "{:.1f}")
    return f"{fin} | {sat} | {tilt} | {settle} | {m['diverged']} |\n"


def admissible(m: dict[str, Any], ref: dict[str, Any] | None = None) -> bool:
    """Within the tuning bounds; `ref`: the paper-gain FT's run on the same scenario (the
    moment-activity reference)."""
    return not BOUNDS.violations(m, ref.get("moment_activity") if ref else None)


def make_table(
    metrics: dict[str, Any], names: tuple[str, ...], not_tuned: tuple[str, ...] = ()
) -> str:
    """The main table; `not_tuned`: controllers whose search found no admissible gains."""
    lines = ["| metric | " + " | ".join(names) + " | best |", "|---|" + "---|" * (len(names) + 1)]
    gains = [
        "NO admissible gains found by the tuning: the former ones" if n in not_tuned
        else TUNED_ON.get(n, "")
        for n in names
    ]  # fmt: skip
    lines.append("| gains | " + " | ".join(gains) + " | |")
    wins: dict[str, str] = {}
    for key, label, scale, fmt, better in ROWS:
        vals = [metrics[n].get(key) for n in names]
        cells = [_fmt(v, scale, fmt) for v in vals]
        best = ""
        if better and all(isinstance(v, int | float) for v in vals):
            pick = min if better == "min" else max
            b = pick(range(len(names)), key=lambda i: vals[i])
            cells[b] = f"**{cells[b]}**"
            best = names[b]
            wins[key] = best
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {best} |")
    lines.append(
        "| within the tuning bounds | "
        + " | ".join("yes" if admissible(metrics[n], metrics.get("ft")) else "NO" for n in names)
        + " | |"
    )
    mm = [metrics[n]["max_applied_moment"] for n in names]
    lines.append(
        "| max applied moment abs (u2, u3, u4) | "
        + " | ".join(", ".join(f"{x:.2f}" for x in m) for m in mm)
        + " | |"
    )
    obs = []
    for n in names:
        o = metrics[n].get("observer_rms_error")
        obs.append(
            "n/a (no observer)"
            if not o
            else f"{o['position_mps2']:.3f} / {o['attitude_radps2']:.3f}"
        )
    lines.append(
        "| observer RMS error vs lumped disturbance, pos [m/s^2] / att [rad/s^2] | "
        + " | ".join(obs)
        + " | |"
    )
    text = "\n".join(lines) + "\n"
    notes = []
    for key in ("rms_position_error_m", "settling_time_s", "max_position_error_m"):
        if key in wins and not wins[key].startswith("ft"):
            notes.append(
                f"- A tuned baseline ({wins[key]}) beats the finite-time controller on `{key}`."
            )
    if notes:
        text += "\n" + "\n".join(notes) + "\n"
    elif wins:
        text += "\nA finite-time controller is best on RMS, maximum error and settling time.\n"
    return text


def _cell(m: dict[str, Any] | None, ref: dict[str, Any] | None = None) -> str:
    if m is None:
        return "n/a (no admissible gains, or not run)"
    if m["diverged"]:
        return f"**diverged** (tilt {_fmt(m['max_tilt_deg'], 1.0, '{:.0f}')} deg)"
    rms = _fmt(m["rms_position_error_m"], 100.0, "{:.2f}")
    tilt = _fmt(m["max_tilt_deg"], 1.0, "{:.0f}")
    sat = _fmt(m["thrust_saturated_fraction"], 100.0, "{:.1f}")
    loss = _fmt(m["altitude_loss_m"], 1.0, "{:.2f}")
    flag = "" if admissible(m, ref) else " (out of bounds)"
    return f"{rms} cm, {tilt} deg, {sat} %, {loss} m{flag}"


def scenario_table(results: dict[str, dict[str, dict]], names: tuple[str, ...]) -> str:
    """One row per scenario: 'RMS, max tilt, thrust saturated %, altitude loss' per controller,
    then the mean RMS of the non-diverged runs and the count of diverged ones."""
    head = "| scenario | " + " | ".join(names) + " |\n|---|" + "---|" * len(names) + "\n"
    rows = ""
    for sc, per in results.items():
        ref = per.get("ft")
        rows += f"| {sc} | " + " | ".join(_cell(per.get(n), ref) for n in names) + " |\n"
    mean = []
    for n in names:
        ms = [per[n] for per in results.values() if per.get(n) is not None]
        ok = [m["rms_position_error_m"] for m in ms if not m["diverged"]]
        bad = sum(1 for m in ms if m["diverged"])
        out = sum(
            1 for sc, per in results.items() if per.get(n) and not admissible(per[n], per.get("ft"))
        )
        avg = f"{100 * sum(ok) / len(ok):.2f} cm" if ok else "n/a"
        mean.append(f"mean RMS {avg}; diverged {bad}/{len(ms)}; out of bounds {out}/{len(ms)}")
    rows += "| **all** | " + " | ".join(mean) + " |\n"
    return head + rows


def sweep_table(summary: dict[str, Any]) -> str:
    meta = summary.get("meta", {})
    names = [k for k in summary if k != "meta"]
    text = (
        f"{meta.get('n')} random scenarios per controller (seed {meta.get('seed')}, "
        f"{meta.get('rate_hz')} Hz, ranges in experiments/sweep_ranges.toml), "
        f"{meta.get('failed_runs', 0)} runs failed.\n\n"
        "| controller | RMS median / p90 / max [cm] | max tilt median / p90 / max [deg] | "
        "diverged |\n|---|---|---|---|\n"
    )
    for n in names:
        r, t = summary[n]["rms_position_error_m"], summary[n]["max_tilt_deg"]
        f = lambda v, k: "n/a" if v is None else f"{v * k:.2f}"  # noqa: E731
        text += (
            f"| {n} | {f(r['median'], 100)} / {f(r['p90'], 100)} / {f(r['max'], 100)} | "
            f"{f(t['median'], 1)} / {f(t['p90'], 1)} / {f(t['max'], 1)} | "
            f"{summary[n]['diverged_fraction']:.3f} |\n"
        )
    return text


def _metrics(r: RunResult) -> dict[str, Any]:
    return compute_metrics(r, r.meta["thrust_max_n"], r.meta["moment_max"])


def _cache_key(task: dict[str, Any]) -> str:
    import hashlib

    # only what the run depends on: the controller's own gains table, not the others'
    p: ControlParams = task["params"]
    gains = getattr(p, task["controller"])
    fields = {k: v for k, v in sorted(task.items()) if k not in ("group", "key", "cache", "params")}
    fields["params"] = (p.vehicle, p.limits, gains)
    return hashlib.sha1(repr(fields).encode()).hexdigest()[:16]


def study_run(task: dict[str, Any]) -> tuple[dict[str, Any], RunResult | None]:
    """One run of the study on a dask worker: (its metrics, the run itself if `keep`).
    With task["cache"] (a folder), a run flown before with the same inputs (controller,
    scenario, gains, rate...) is read back instead of flown again."""
    cache = Path(task["cache"]) / f"{_cache_key(task)}.pkl" if task.get("cache") else None
    if cache is not None and cache.exists():
        import pickle

        return pickle.loads(cache.read_bytes())
    out = _study_run(task)
    if cache is not None:
        import pickle

        cache.parent.mkdir(parents=True, exist_ok=True)
        cache.write_bytes(pickle.dumps(out))
    return out


def _study_run(task: dict[str, Any]) -> tuple[dict[str, Any], RunResult | None]:
    rate = task.get("rate_hz", 1000.0)
    r = run_scenario(
        task["controller"],
        scenario=task["scenario"],
        params=task["params"],
        mass_kg=task.get("mass_kg"),
        name=task["name"],
        rate_hz=rate,
        physics_rate_hz=None if rate == 1000.0 else rate,
        duration_s=task.get("duration_s"),
        record_internals=task.get("keep", False) or rate == 1000.0,
    )
    return _metrics(r), (r if task.get("keep") else None)


def study_tasks(base: ControlParams, extras: bool) -> list[dict[str, Any]]:
    """Every run of the study: (group, key) says where its metrics go."""
    fair = fair_params(base)
    t: list[dict[str, Any]] = [
        {"group": "main", "key": n, "controller": n, "scenario": SCENARIO, "params": fair,
         "name": n, "keep": True}
        for n in CONTROLLERS
    ]  # fmt: skip
    if not extras:
        return t
    # the training scenarios' scores come from the tuning itself (results/tuning); the
    # held-out ones fly as the tuning did (HELDOUT_RATE_HZ, HELDOUT_DURATION_S: CPU)
    for sc in HELDOUT:
        for n in CONTROLLERS:
            t.append({"group": "heldout", "key": (sc, n), "controller": n, "scenario": sc,
                      "params": fair, "name": f"{n}_{sc}", "rate_hz": HELDOUT_RATE_HZ,
                      "duration_s": HELDOUT_DURATION_S})  # fmt: skip
    for n in CONTROLLERS:  # 8 s are enough to fall 25 m
        t.append({"group": "heavy", "key": n, "controller": n, "scenario": SCENARIO,
                  "params": fair, "mass_kg": HEAVY_MASS_KG, "name": f"{n}_heavy",
                  "duration_s": 8.0})  # fmt: skip
    # two checks only (CPU): the ablations are one `--params` run away (docs/controller.md)
    ablations: list[tuple[str, ControlParams]] = [
        ("paper_limits_no_tilt_limit", base),
        ("observers_off", ablation_params(fair, observers=False)),
    ]
    for label, p in ablations:
        t.append({"group": "ablation", "key": label, "controller": "ft", "scenario": SCENARIO,
                  "params": p, "name": f"ft_{label}"})  # fmt: skip
    for label, (ctrl, p) in former_baselines(base).items():
        for sc, rate, dur in (
            (SCENARIO, 1000.0, None),
            ("strong_disturbance", HELDOUT_RATE_HZ, HELDOUT_DURATION_S),
        ):
            t.append({"group": "former", "key": (label, sc), "controller": ctrl,
                      "scenario": sc, "params": p, "name": f"{label}_{sc}",
                      "rate_hz": rate, "duration_s": dur})  # fmt: skip
    return t


def training_scores(path: Path) -> dict[str, Any]:
    """The tuning's own runs on TRAIN: the chosen candidates (ft: the paper's incumbent for
    "ft", the chosen one for "ft_tuned")."""
    t = json.loads(path.read_text())
    out: dict[str, dict[str, dict]] = {}
    pick = {"ft": ("ft", 0), "ft_tuned": ("ft", None), "pid": ("pid", None), "smc": ("smc", None)}
    for name, (kind, row) in pick.items():
        if kind not in t:
            continue
        chosen = t[kind]["rows"][row] if row is not None else t[kind]["best"]
        if chosen is None:
            continue
        for sc, m in chosen["runs"].items():
            out.setdefault(sc, {})[name] = m
    meta = t.get("meta", {})
    return {
        "path": str(path),
        "not_tuned": [k for k in ("pid", "smc") if k in t and t[k]["best"] is None]
        + (["ft_tuned"] if "ft" in t and t["ft"]["best"] is None else []),
        "rate_hz": meta.get("rate_hz", 0.0),
        "budget": meta.get("budget_per_controller"),
        "train": out,
    }


def run_study(
    out: Path,
    params_path: str | None = None,
    extras: bool = True,
    save_runs: bool = True,
    sweep_summary: Path | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    processes: bool = True,
    cache: bool = False,
    controllers: tuple[str, ...] = ("ft", "ft_tuned", "pid", "smc"),
) -> dict:
    """Every run of the study on a dask cluster (a local one by default), then the table,
    the JSON and the figures in `out`."""
    from experiments.parallel import open_client, run_tasks

    out.mkdir(parents=True, exist_ok=True)
    base = load_params(params_path)
    t0 = time.perf_counter()
    tasks = [t for t in study_tasks(base, extras) if t["controller"] in controllers]
    if cache:
        for t in tasks:
            t["cache"] = str(out / "cache")
    with open_client(scheduler, workers, processes) as client:
        results, failures = run_tasks(client, study_run, tasks)
    if failures:
        raise RuntimeError("study runs failed: " + "; ".join(f.reason for f in failures))
    runs: dict[str, RunResult] = {}
    metrics: dict[str, Any] = {}
    sets: dict[str, dict[str, dict]] = {"heldout": {}}
    heavy: dict[str, Any] = {}
    abl: dict[str, Any] = {}
    former: dict[str, dict[str, Any]] = {}
    for task, (m, run) in zip(tasks, results, strict=True):
        g, k = task["group"], task["key"]
        if g == "main":
            metrics[k], runs[k] = m, run
        elif g in sets:
            sets[g].setdefault(k[0], {})[k[1]] = m
        elif g == "heavy":
            heavy[k] = m
        elif g == "ablation":
            abl[k] = m
        else:
            former.setdefault(k[0], {})[k[1]] = m
    for name in CONTROLLERS:
        m = metrics[name]
        print(
            f"{name:8s} rms {m['rms_position_error_m'] * 100:.2f} cm  tilt "
            f"{m['max_tilt_deg']:.1f} deg  settle {m['settling_time_s']} s",
            flush=True,
        )
        if save_runs:
            save_npz(runs[name], out / "runs" / f"{name}.npz")
    extra: dict[str, Any] = {}
    if extras:
        extra["scenario_sets"] = sets
        extra["heavy_vehicle"] = {
            "plant_mass_kg": HEAVY_MASS_KG,
            "controller_mass_kg": base.vehicle.mass_kg,
            **heavy,
        }
        extra["ft_ablations"] = abl
        extra["former_baselines"] = former
    tuning_json = Path("results/tuning/tuning.json")
    if extras and tuning_json.exists():
        extra["tuning"] = training_scores(tuning_json)
    sweep = None
    if sweep_summary is not None and sweep_summary.exists():
        sweep = json.loads(sweep_summary.read_text())
        extra["sweep"] = sweep
    metrics["extra"] = extra
    metrics["meta"] = {
        "scenario": SCENARIO,
        "rate_hz": 1000.0,
        "state": "true state (no sensors)",
        "limits": "vehicle's thrust/moment limits, tilt limit "
        f"{TILT_LIMIT_DEG:g} deg for every controller",
        "tuned_on": list(TRAIN),
        "heldout": list(HELDOUT),
        "bounds": dataclasses.asdict(BOUNDS),
        "rms_window_s": [5.0, 20.0],
        "max_window_s": [10.0, 20.0],
        "settling_band_m": 0.1,
        "wall_s": time.perf_counter() - t0,
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    (out / "table.md").write_text(report(metrics, sweep_summary if sweep else None))
    paths = figures.all_figures(runs, out)
    print(f"wrote {out / 'metrics.json'}, {out / 'table.md'} and {len(paths)} figures", flush=True)
    return metrics


def report(metrics: dict[str, Any], sweep_path: Path | None) -> str:
    extra = metrics["extra"]
    b = BOUNDS
    text = (
        "# The paper's comparison (scenarios/paper.toml, 1 kHz, true state)\n\n"
        f"Every controller flies with the vehicle's limits (9 N, 8) and a {TILT_LIMIT_DEG:g} deg "
        "tilt limit. Tuned rows were tuned by `python -m experiments.tuning` on "
        f"{', '.join(TRAIN)} under one set of rules (docs/controller.md): same budget, "
        f"objective (mean RMS), rate and true state; admissible only if, on every training "
        f"scenario, max tilt <= {b.max_tilt_deg:g} deg, thrust saturated <= "
        f"{b.max_thrust_saturated_fraction:.0%} of periods, altitude loss <= "
        f"{b.max_altitude_loss_m:g} m, moment activity <= {b.moment_activity_factor:g}x the "
        "paper-gain ft's on the same scenario, no divergence.\n\n"
    )
    tr = extra.get("tuning") or {}
    text += make_table(metrics, CONTROLLERS, tuple(tr.get("not_tuned", ())))
    if not extra:
        return text
    cell_doc = (
        "Each cell: RMS [5, 20] s, max tilt, thrust saturated (% of periods), altitude loss;"
        " 'out of bounds' = outside the tuning bounds above.\n\n"
    )
    sets = extra["scenario_sets"]
    text += "\n## Training scenarios (what the tuned rows were tuned on)\n\n"
    tr = extra.get("tuning")
    if tr:
        text += (
            f"From {tr['path']} (the search itself, {tr['rate_hz']:g} Hz, budget "
            f"{tr['budget']} candidates per controller): the chosen candidate's runs; for ft the "
            "paper's gains (the search's first candidate).\n\n" + cell_doc
        )
        text += scenario_table(tr["train"], CONTROLLERS)
    else:
        text += "No results/tuning/tuning.json: run `make tune` for the training scores.\n"
    text += (
        "\n## Held-out scenarios (none of them seen by the tuning)\n\n"
        f"{HELDOUT_RATE_HZ:g} Hz (control and RK4) and {HELDOUT_DURATION_S:g} s runs as in the "
        f"tuning (RMS over [5, {HELDOUT_DURATION_S:g}] s). " + cell_doc
    )
    text += scenario_table(sets["heldout"], CONTROLLERS)
    text += "\n## Sweep (`make sweep`)\n\n"
    if "sweep" in extra:
        text += f"From {sweep_path}:\n\n" + sweep_table(extra["sweep"])
    else:
        text += "No results/sweep/summary.json: run `make sweep` first, then `make paper`.\n"
    text += (
        "\n## Checks\n\n| run | RMS [5, 20] s [cm] | final error [m] | thrust saturated "
        "| max tilt [deg] | settling [s] | diverged |\n|---|---|---|---|---|---|---|\n"
    )
    for name, m in extra["heavy_vehicle"].items():
        if isinstance(m, dict):
            rms = _fmt(m["rms_position_error_m"], 100.0, "{:.1f}")
            settle = _fmt(m["settling_time_s"], 1.0, "{:.3f}")
            text += f"| {name}, plant mass {HEAVY_MASS_KG} kg (m g > 9 N), 8 s | {rms} | "
            text += _tail(m, settle)
    for name, m in extra["ft_ablations"].items():
        rms = _fmt(m["rms_position_error_m"], 100.0, "{:.2f}")
        settle = _fmt(m["settling_time_s"], 1.0, "{:.3f}")
        text += f"| ft, {name.replace('_', ' ')} | {rms} | " + _tail(m, settle)
    text += (
        "\n## The former baselines (RMS-optimal on the paper scenario alone, no bounds, no "
        f"tilt limit)\n\npaper at 1 kHz, 20 s; strong_disturbance at {HELDOUT_RATE_HZ:g} Hz, "
        f"{HELDOUT_DURATION_S:g} s. " + cell_doc
    )
    former = extra["former_baselines"]
    scen = list(next(iter(former.values())))
    per_sc = {sc: {k: former[k].get(sc) for k in former} for sc in scen}
    text += scenario_table(per_sc, tuple(former))
    return text


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/paper", help="output directory")
    ap.add_argument("--params", default=None, help="controller gains TOML (default: gains.toml)")
    ap.add_argument(
        "--no-extras", action="store_true", help="skip the scenario sets, checks and ablations"
    )
    ap.add_argument("--no-npz", action="store_true", help="do not write the time series")
    ap.add_argument(
        "--sweep", default="results/sweep/summary.json", help="sweep summary to include if present"
    )
    ap.add_argument("--scheduler", default=None, help="dask scheduler (default: a local cluster)")
    ap.add_argument("--workers", type=int, default=None, help="local cluster worker processes")
    ap.add_argument(
        "--cache", action="store_true", help="reuse runs flown before with the same inputs"
    )
    ap.add_argument(
        "--prefetch", default=None, help="only fly these controllers' runs into the cache, e.g. ft"
    )
    a = ap.parse_args(argv)
    from experiments.parallel import SchedulerUnreachable

    if a.prefetch:
        from experiments.parallel import open_client, run_tasks

        base = load_params(a.params)
        wanted = a.prefetch.split(",")
        tasks = [t for t in study_tasks(base, not a.no_extras)
                 if t["controller"] in wanted or t["group"] == "former"]  # fmt: skip
        for t in tasks:
            t["cache"] = str(Path(a.out) / "cache")
        with open_client(a.scheduler, a.workers) as client:
            _, failures = run_tasks(client, study_run, tasks)
        print(f"prefetched {len(tasks) - len(failures)} of {len(tasks)} runs")
        return 0

    try:
        run_study(
            Path(a.out),
            a.params,
            extras=not a.no_extras,
            save_runs=not a.no_npz,
            sweep_summary=Path(a.sweep),
            scheduler=a.scheduler,
            workers=a.workers,
            cache=a.cache,
        )
    except SchedulerUnreachable as e:
        print(f"paper: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
