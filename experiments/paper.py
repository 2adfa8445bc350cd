"""The paper's study in one command: `python -m experiments.paper --out results/paper`.

Runs the paper's scenario (scenarios/paper.toml: xi_0 = (2, 1, 0), D_t = sin t, ...) with the
finite-time controller and the tuned PID and SMC baselines at 1 kHz on the true state, then
the checks that keep the result honest: a vehicle heavier than 9 N can lift (must fail) and the
ablations of the finite-time scheme. Writes metrics.json, table.md, PNG figures and the time
series (runs/*.npz).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

from autopilot.control.params import ControlParams, load_params
from experiments import figures
from experiments.closed_loop import RunResult, run_scenario, save_npz
from experiments.metrics import compute_metrics

SCENARIO = "paper"
HEAVY_MASS_KG = 1.0  # m g = 9.81 N > 9 N: cannot even hover


def ablation_params(base: ControlParams, **switches: Any) -> ControlParams:
    ab = dataclasses.replace(base.ft.ablation, **switches)
    return dataclasses.replace(base, ft=dataclasses.replace(base.ft, ablation=ab))


def alternative_tunings(base: ControlParams) -> dict[str, tuple[str, ControlParams]]:
    """The fastest-settling admissible candidates of experiments/tune_baselines.py (the shipped
    gains are the RMS-optimal ones): shown so that no metric is won by the choice of objective."""
    from autopilot.control.params import PIDAxes, SMCAxes

    def pid_axes(w: float, i_max: float) -> PIDAxes:
        return PIDAxes(kp=(3 * w * w,) * 3, ki=(w**3,) * 3, kd=(3 * w,) * 3, i_max=(i_max,) * 3)

    pid = dataclasses.replace(base.pid, position=pid_axes(2.5, 2.0), attitude=pid_axes(10.0, 20.0))
    smc_pos = SMCAxes(lam=(6.0,) * 3, k_lin=(2.0,) * 3, k_sw=(5.0,) * 3, phi=(0.2,) * 3)
    smc_att = SMCAxes(lam=(20.0,) * 3, k_lin=(20.0,) * 3, k_sw=(5.0,) * 3, phi=(0.2,) * 3)
    smc = dataclasses.replace(base.smc, position=smc_pos, attitude=smc_att)
    return {
        "pid_settling_tuned": ("pid", dataclasses.replace(base, pid=pid)),
        "smc_settling_tuned": ("smc", dataclasses.replace(base, smc=smc)),
    }


def tilt_params(base: ControlParams, tilt_deg: float) -> ControlParams:
    return dataclasses.replace(base, limits=dataclasses.replace(base.limits, tilt_max_deg=tilt_deg))


ROWS = [
    # key, label, unit scale, format, better ("min" / "max" / None)
    ("rms_position_error_m", "RMS position error, t in [5, 20] s [cm]", 100.0, "{:.2f}", "min"),
    ("max_position_error_m", "max position error, t in [10, 20] s [cm]", 100.0, "{:.2f}", "min"),
    ("settling_time_s", "settling time into 0.1 m [s]", 1.0, "{:.3f}", "min"),
    (
        "rms_attitude_error_rad",
        "RMS roll/pitch tracking error [deg]",
        57.29577951308232,
        "{:.3f}",
        "min",
    ),
    (
        "moment_activity",
        "moment activity: mean abs change of applied u2..u4 per period",
        1.0,
        "{:.5f}",
        None,
    ),
    ("thrust_saturated_fraction", "thrust saturated (fraction of periods)", 1.0, "{:.4f}", None),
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
    return f"{fin} | {sat} | {settle} | {m['diverged']} |\n"


def make_table(metrics: dict[str, Any], names: tuple[str, ...]) -> str:
    lines = ["| metric | " + " | ".join(names) + " | best |", "|---|" + "---|" * (len(names) + 1)]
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
        if key in wins and wins[key] != "ft":
            notes.append(
                f"- A tuned baseline ({wins[key]}) beats the finite-time controller on `{key}`."
            )
    if notes:
        text += "\n" + "\n".join(notes) + "\n"
    elif wins:
        text += "\nThe finite-time controller is best on RMS, maximum error and settling time.\n"
    return text


def run_study(
    out: Path, params_path: str | None = None, extras: bool = True, save_runs: bool = True
) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    base = load_params(params_path)
    runs: dict[str, RunResult] = {}
    metrics: dict[str, Any] = {}
    t0 = time.perf_counter()
    for name in ("ft", "pid", "smc"):
        r = run_scenario(name, scenario=SCENARIO, params=base)
        runs[name] = r
        metrics[name] = compute_metrics(r, base.limits.thrust_max_n, base.limits.moment_max)
        print(
            f"{name:4s} rms {metrics[name]['rms_position_error_m'] * 100:.2f} cm  "
            f"settle {metrics[name]['settling_time_s']} s  wall {r.wall_s:.2f} s",
            flush=True,
        )
        if save_runs:
            save_npz(r, out / "runs" / f"{name}.npz")
    extra: dict[str, Any] = {}
    if extras:
        heavy = {}
        for name in ("ft", "pid", "smc"):
            r = run_scenario(
                name, scenario=SCENARIO, params=base, mass_kg=HEAVY_MASS_KG, name=f"{name}_heavy"
            )
            heavy[name] = compute_metrics(r, base.limits.thrust_max_n, base.limits.moment_max)
            print(f"heavy {name}: diverged {heavy[name]['diverged']}", flush=True)
        extra["heavy_vehicle"] = {
            "plant_mass_kg": HEAVY_MASS_KG,
            "controller_mass_kg": base.vehicle.mass_kg,
            **heavy,
        }
        abl = {}
        for label, sw in (
            ("network_off", {"network": False}),
            ("observers_off", {"observers": False}),
            ("auxiliary_off", {"auxiliary": False}),
            ("finite_time_off", {"finite_time": False}),
            (
                "all_off",
                {"network": False, "observers": False, "auxiliary": False, "finite_time": False},
            ),
        ):
            r = run_scenario(
                "ft", scenario=SCENARIO, params=ablation_params(base, **sw), name=f"ft_{label}"
            )
            abl[label] = compute_metrics(r, base.limits.thrust_max_n, base.limits.moment_max)
        r = run_scenario("ft", scenario=SCENARIO, params=tilt_params(base, 30.0), name="ft_tilt30")
        abl["tilt_limit_30deg"] = compute_metrics(
            r, base.limits.thrust_max_n, base.limits.moment_max
        )
        extra["ft_ablations"] = abl
        alt = {}
        for label, (ctrl, p) in alternative_tunings(base).items():
            r = run_scenario(ctrl, scenario=SCENARIO, params=p, name=label)
            alt[label] = compute_metrics(r, base.limits.thrust_max_n, base.limits.moment_max)
        extra["alternative_tunings"] = alt
        print(
            "ablations: "
            + ", ".join(f"{k} {v['rms_position_error_m'] * 100:.2f} cm" for k, v in abl.items())
        )
    metrics["extra"] = extra
    metrics["meta"] = {
        "scenario": SCENARIO,
        "rate_hz": 1000.0,
        "state": "true state (no sensors)",
        "rms_window_s": [5.0, 20.0],
        "max_window_s": [10.0, 20.0],
        "settling_band_m": 0.1,
        "wall_s": time.perf_counter() - t0,
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    table = "# The paper's comparison (scenarios/paper.toml, 1 kHz, true state)\n\n"
    table += make_table(metrics, ("ft", "pid", "smc"))
    if extra:
        table += "\n## Checks\n\n| run | RMS [5, 20] s [cm] | final error [m] | thrust saturated "
        table += "| settling [s] | diverged |\n|---|---|---|---|---|---|\n"
        for name, m in extra["heavy_vehicle"].items():
            if isinstance(m, dict):
                rms = _fmt(m["rms_position_error_m"], 100.0, "{:.1f}")
                settle = _fmt(m["settling_time_s"], 1.0, "{:.3f}")
                table += f"| {name}, plant mass {HEAVY_MASS_KG} kg (m g > 9 N) | {rms} | "
                table += _tail(m, settle)
        for name, m in extra["ft_ablations"].items():
            rms = _fmt(m["rms_position_error_m"], 100.0, "{:.2f}")
            settle = _fmt(m["settling_time_s"], 1.0, "{:.3f}")
            table += f"| ft, {name.replace('_', ' ')} | {rms} | " + _tail(m, settle)
        table += (
            "\n## Baselines tuned for settling instead of RMS (same grid, same admissibility)\n\n"
            "| run | RMS [5, 20] s [cm] | max [10, 20] s [cm] | settling [s] | beats ft on |\n"
            "|---|---|---|---|---|\n"
        )
        ft = metrics["ft"]
        for name, m in extra["alternative_tunings"].items():
            wins = [
                k
                for k in ("rms_position_error_m", "max_position_error_m", "settling_time_s")
                if m[k] is not None and ft[k] is not None and m[k] < ft[k]
            ]
            table += (
                f"| {name} | {_fmt(m['rms_position_error_m'], 100.0, '{:.2f}')} | "
                f"{_fmt(m['max_position_error_m'], 100.0, '{:.2f}')} | "
                f"{_fmt(m['settling_time_s'], 1.0, '{:.3f}')} | {', '.join(wins) or '-'} |\n"
            )
    (out / "table.md").write_text(table)
    paths = figures.all_figures(runs, out)
    print(f"wrote {out / 'metrics.json'}, {out / 'table.md'} and {len(paths)} figures", flush=True)
    return metrics


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/paper", help="output directory")
    ap.add_argument("--params", default=None, help="controller gains TOML (default: gains.toml)")
    ap.add_argument(
        "--no-extras", action="store_true", help="skip the heavy-vehicle and ablation runs"
    )
    ap.add_argument("--no-npz", action="store_true", help="do not write the time series")
    a = ap.parse_args(argv)
    run_study(Path(a.out), a.params, extras=not a.no_extras, save_runs=not a.no_npz)
    return 0


if __name__ == "__main__":
    sys.exit(main())
