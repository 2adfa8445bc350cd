"""`make compare`: the paper's scenario through the real processes, quadsil's three control
laws and PX4 side by side, on the same plant (simplant), sensors, link and vehicle.

    python -m experiments.compare --out results/compare [--instance 3] [--estimator ekf]

- `ft`, `pid`, `smc`: simplant + quadsil's autopilot (`--controller`), lockstep over UDP, the
  paper's scenario (air start at xi_0, `scenarios/paper.toml`; `--scenario calm`: the same
  without disturbances, `scenarios/paper_calm.toml`), on the autopilot's
  sensor-based estimator by default (`--estimator truth`: on ground truth, as `make paper`).
- `ft_motors`, `pid_motors`, `smc_motors`: the same laws driving the four quad-x motors PX4
  drives (`autopilot --mixer simplant/vehicles/quad_x.toml` on `simplant --vehicle quad_x`:
  quadsil/mixer.py, PX4's allocation priority), the like-for-like rows beside PX4.
- `px4`: simplant + PX4 SITL (EKF2, its cascaded controllers, default gains on the vehicle's
  px4/quad_x.params), offboard position + velocity + acceleration setpoints of the same
  reference (experiments/compare_px4.py: ground start, take-off to xi_0, then the paper's run).
  `px4_tuned` with `--px4-tuned` (compare_px4.PX4_TUNED: which gains and why).

Writes `metrics.json` (one entry per run: the metrics of experiments.metrics.flight_metrics
over the paper's windows, plus how it was flown), `table.md` and the paper-style figures
(experiments.figures) with every run. Where PX4 (or a baseline) wins, the table says so.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.trajectory import make_trajectory
from experiments.closed_loop import RunResult
from experiments.sil import SilRun, run_scenario_sil, tracking_metrics

QUADSIL = ("ft", "pid", "smc")
# the same laws driving the quad-x motors through quadsil's mixer (autopilot --mixer), on
# simplant --vehicle quad_x: PX4's actuators, for a like-for-like row
ON_MOTORS = tuple(f"{n}_motors" for n in QUADSIL)
QUAD_X_TOML = Path(__file__).resolve().parents[1] / "simplant" / "vehicles" / "quad_x.toml"
SCENARIOS_DIR = Path(__file__).resolve().parents[1] / "scenarios"
# --scenario: (quadsil's scenario, PX4's: the same with a ground start, see compare_px4)
VARIANTS = {
    "paper": ("paper", SCENARIOS_DIR / "paper_px4.toml"),
    "calm": ("paper_calm", SCENARIOS_DIR / "paper_px4_calm.toml"),
}
METRIC_ROWS = (  # key, label, scale, format, better
    ("rms_position_error_m", "RMS position error, t in [5, 20] s", 100.0, "{:.2f} cm", "min"),
    ("max_position_error_m", "max position error, t in [10, 20] s", 100.0, "{:.2f} cm", "min"),
    ("settling_time_s", "settling time into 0.1 m", 1.0, "{:.2f} s", "min"),
    ("max_tilt_deg", "max tilt", 1.0, "{:.1f} deg", "min"),
    ("thrust_saturated_fraction", "thrust at its 9 N limit (periods)", 100.0, "{:.1f} %", "min"),
    ("altitude_loss_m", "altitude loss", 1.0, "{:.3f} m", "min"),
    ("quad_x_feasible_fraction", "wrench within the quad-x motors' reach, t >= 5 s", 100.0,
     "{:.0f} %", None),
    ("diverged", "diverged", None, "{}", None),
)
SETUP_ROWS = (("autopilot", "autopilot"), ("gains", "gains"), ("estimator", "state from"),
              ("actuators", "actuators"), ("rate_hz", "HIL rate [Hz]"))  # fmt: skip


def quad_x_feasible_fraction(u_applied: np.ndarray, vehicle: str = "quad_x") -> float:
    """Fraction of periods whose applied wrench (u1 N, u2..u4; rows) the quad-x motors of
    `vehicle` could produce, every motor's thrust within [0, motor_thrust_max_n]: how much of
    a wrench-driven run (quadsil's link grants moments independent of the thrust, up to 8)
    a real quad x of the same body could fly. PX4 drives those motors: 1 by construction."""
    from simplant.config import load_vehicle
    from simplant.motors import quad_x_rotors, wrench_from_thrusts

    v = load_vehicle(vehicle)
    a = v.actuators
    rotors = quad_x_rotors(v.arm_length_m, a.yaw_moment_m)
    b = np.array([wrench_from_thrusts(np.eye(4)[i], rotors, v.arm_length_m) for i in range(4)]).T
    thrusts = np.asarray(u_applied, dtype=float) @ np.linalg.inv(b).T
    tol = 1e-6 * a.motor_thrust_max_n
    ok = np.all((thrusts >= -tol) & (thrusts <= a.motor_thrust_max_n + tol), axis=1)
    return float(np.mean(ok)) if ok.size else math.nan


def run_result(name: str, log: dict[str, np.ndarray], traj: Any, meta: dict) -> RunResult:
    """A plant log (simplant's --log columns, time from the reference's 0) as a RunResult, so
    the paper's figures (experiments.figures) draw it; what a log lacks is zero."""
    t = log["t_s"]
    n = t.size
    refs = [traj.sample(float(x)) for x in t]
    z3 = np.zeros((n, 3))
    cols = lambda *k: np.column_stack([log[c] for c in k])  # noqa: E731
    return RunResult(
        name=name, dt_s=float(t[1] - t[0]) if n > 1 else 0.0, t_s=t,
        position_m=cols("x_m", "y_m", "z_m"), velocity_mps=cols("vx_mps", "vy_mps", "vz_mps"),
        euler_rad=cols("phi_rad", "theta_rad", "psi_rad"), euler_rate_radps=z3,
        ref_position_m=np.array([r.position_m for r in refs]),
        ref_velocity_mps=np.array([r.velocity_mps for r in refs]),
        ref_yaw_rad=np.array([r.yaw_rad for r in refs]),
        u_commanded=cols("u1_cmd", "u2_cmd", "u3_cmd", "u4_cmd"),
        u_applied=cols("u1_app", "u2_app", "u3_app", "u4_app"),
        lumped_t_mps2=z3, lumped_tau_radps2=z3, meta=meta,
    )  # fmt: skip


def quadsil_run(name: str, scenario: str, estimator: str, rate_hz: float
                ) -> tuple[dict, RunResult]:  # fmt: skip
    """One of quadsil's laws through simplant + autopilot on `scenario` (the paper's);
    `<law>_motors`: the same law on the quad-x motors (autopilot --mixer, PX4's actuators)."""
    law, motors = name.removesuffix("_motors"), name.endswith("_motors")
    more = {"vehicle": "quad_x", "extra_autopilot": ["--mixer", str(QUAD_X_TOML)]} if motors else {}
    run, m = run_scenario_sil(scenario, controller=law, estimator=estimator, rate_hz=rate_hz,
                              **more)  # fmt: skip
    m.update(autopilot="quadsil", gains=f"gains.toml [{law}]" if law != "ft" else
             "the paper's (gains.toml [ft])", estimator={"ekf": "quadsil EKF (sensors)",
             "truth": "ground truth"}[estimator], rate_hz=rate_hz, wall_s=run.wall_s,
             actuators="quad_x motors (quadsil mixer, quad_x.toml)" if motors else
             "wrench (u1..u4)")  # fmt: skip
    if motors:
        m["rejected_motor_commands"] = run.plant_stats().get("rejected_motor_commands")
    meta = {"scenario": scenario, "thrust_max_n": 9.0, "moment_max": 8.0}
    r = run_result(name, run.log, make_trajectory("paper"), meta)
    late = r.u_applied[r.t_s >= 5.0]
    m["quad_x_feasible_fraction"] = 1.0 if motors else quad_x_feasible_fraction(late)
    return m, r


def px4_run(name: str, out: Path, scenario: Path, instance: int, params: dict[str, str],
            speed_factor: str = "1") -> tuple[dict, RunResult]:  # fmt: skip
    """PX4 on simplant through the same reference (experiments.compare_px4).

    PX4's reference comes from outside (offboard setpoints, answered to its own
    LOCAL_POSITION_NED), so a client delayed by a busy machine hands it a setpoint that is
    old by that delay times the speed factor. Paced at 1x (PX4 SITL's default) the age is the
    client's wall latency, as for a companion computer; unpaced on a loaded machine it was
    not: px4_tuned in calm air, 13.7 cm RMS at 1x, 14.4 cm unpaced at load ~3, 41.5 cm
    unpaced at load ~5 (session 5). quadsil's laws compute their reference on board."""
    from experiments.compare_px4 import fly_px4_paper

    r = fly_px4_paper(out / f"{name}_run", instance=instance, params=params, scenario=scenario,
                      speed_factor=speed_factor)
    traj = make_trajectory("paper")
    m = tracking_metrics(SilRun(r.log, r.wall_s, r.plant_output, ""), traj, 9.0)
    m.update(autopilot="PX4 SITL (none_iris)",
             gains="PX4 defaults" if not params else "tuned: " + ", ".join(
                 f"{k}={v}" for k, v in params.items()),
             estimator="PX4 EKF2 (sensors)", actuators="quad_x motors (px4/quad_x.params)",
             rate_hz=250.0, wall_s=r.wall_s, px4_estimate_error_rms_m=r.estimate_error_rms_m,
             px4_origin_offset_m=r.origin_offset_m, px4_setpoint_rate_hz=r.setpoint_rate_hz,
             px4_takeoff_attempts=r.takeoff_attempts,
             quad_x_feasible_fraction=1.0)  # fmt: skip
    meta = {"scenario": scenario.stem, "thrust_max_n": 9.0, "moment_max": 8.0}
    return m, run_result(name, r.log, traj, meta)


def _fmt(v: Any, scale: float | None, fmt: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    if isinstance(v, bool) or scale is None:
        return str(v)
    return fmt.format(v * scale)


def render_table(metrics: dict[str, dict]) -> str:
    """The comparison as markdown: setup rows, then the metrics with the best of the runs
    that did not diverge in bold, then one line per metric that PX4 or a baseline wins."""
    names = [n for n in metrics if "skipped" not in metrics[n]]
    if not names:
        return "".join(f"- `{n}` was not run: {m['skipped']}\n" for n, m in metrics.items())
    lines = ["| | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for key, label in SETUP_ROWS:
        lines.append(f"| {label} | " + " | ".join(str(metrics[n].get(key, "")) for n in names)
                     + " |")  # fmt: skip
    wins: dict[str, str] = {}
    flying = [n for n in names if not metrics[n].get("diverged")]
    for key, label, scale, fmt, better in METRIC_ROWS:
        cells = [_fmt(metrics[n].get(key), scale, fmt) for n in names]
        vals = {n: v for n in flying if isinstance(v := metrics[n].get(key), int | float)}
        if better and vals:  # a run without the figure (never settled) is not the best
            best = min(vals, key=lambda n: vals[n])
            cells[names.index(best)] = f"**{cells[names.index(best)]}**"
            wins[key] = best
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    text = "\n".join(lines) + "\n"
    notes = [f"- `{n}` was not run: {metrics[n]['skipped']}" for n in metrics
             if "skipped" in metrics[n]]  # fmt: skip
    notes += [f"- `{n}` diverged (error above 1 m after 5 s, or non-finite)." for n in names
              if metrics[n].get("diverged")]  # fmt: skip
    label = {k: lab for k, lab, *_ in METRIC_ROWS}
    notes += [f"- {label[k]}: best is `{w}`, not the finite-time law." for k, w in wins.items()
              if w != "ft"]  # fmt: skip
    return text + ("\n" + "\n".join(notes) + "\n" if notes else "")


def run_compare(out: Path, names: list[str], instance: int, estimator: str, rate_hz: float,
                variant: str = "paper", px4_tuned: dict[str, str] | None = None,
                px4_speed_factor: str = "1") -> dict[str, dict]:  # fmt: skip
    """Every run in `names` on VARIANTS[variant]; metrics.json, table.md and the figures
    into `out`. PX4 flies paced at `px4_speed_factor` (px4_run says why)."""
    from experiments import figures
    from experiments.compare_px4 import PX4_TUNED
    from groundstation.sitl_px4 import Px4Missing, find_peers

    out.mkdir(parents=True, exist_ok=True)
    sc_quadsil, sc_px4 = VARIANTS[variant]
    metrics: dict[str, dict] = {}
    runs: dict[str, RunResult] = {}
    for name in names:
        print(f"compare: {name} ...", flush=True)
        if name in QUADSIL or name in ON_MOTORS:
            metrics[name], runs[name] = quadsil_run(name, sc_quadsil, estimator, rate_hz)
        else:
            try:
                find_peers()
            except Px4Missing as e:
                metrics[name] = {"skipped": str(e)}
                continue
            params = {} if name == "px4" else (px4_tuned or PX4_TUNED)
            try:
                metrics[name], runs[name] = px4_run(name, out, sc_px4, instance, params,
                                                  px4_speed_factor)
            except (RuntimeError, AssertionError) as e:  # PX4 never got to the reference
                metrics[name] = {"skipped": f"PX4 run failed: {e}"}
                continue
        m = metrics[name]
        print(f"compare: {name}: RMS {_fmt(m['rms_position_error_m'], 100, '{:.2f} cm')}, "
              f"diverged {m['diverged']}, {m['wall_s']:.0f} s wall", flush=True)  # fmt: skip
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, default=_json) + "\n")
    (out / "table.md").write_text(render_table(metrics))
    if runs:
        figures.all_figures(runs, out)
    return metrics


def _json(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(f"not JSON: {v!r}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.compare", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("--out", type=Path, default=Path("results/compare"))
    ap.add_argument("--only", default="ft,pid,smc,ft_motors,pid_motors,smc_motors,px4",
                    help="comma-separated runs (<law>_motors: on the quad-x motors)")
    ap.add_argument("--scenario", choices=tuple(VARIANTS), default="paper",
                    help="paper: the paper's scenario; calm: the same without disturbances")
    ap.add_argument("--px4-tuned", action="store_true", help="also PX4 on tuned gains")
    ap.add_argument("--instance", type=int, default=3, help="PX4 instance (ports + I)")
    ap.add_argument("--estimator", choices=("ekf", "truth"), default="ekf",
                    help="quadsil's state: its EKF on simplant's sensors (as PX4) or truth")
    ap.add_argument("--rate", type=float, default=1000.0, help="quadsil's HIL rate, Hz")
    ap.add_argument("--px4-speed-factor", default="1",
                    help="PX4's lockstep pace: 1 (default: its offboard setpoints as fresh as "
                         "a companion computer's), a number, or max")  # fmt: skip
    a = ap.parse_args(argv)
    if a.px4_speed_factor != "max":
        try:
            if not float(a.px4_speed_factor) > 0:
                raise ValueError
        except ValueError:
            print(f"experiments.compare: --px4-speed-factor {a.px4_speed_factor!r}: a positive "
                  "number or max", file=sys.stderr)
            return 2
    names = [n.strip() for n in a.only.split(",") if n.strip()]
    if a.px4_tuned and "px4_tuned" not in names:
        names.append("px4_tuned")
    bad = [n for n in names if n not in (*QUADSIL, *ON_MOTORS, "px4", "px4_tuned")]
    if bad:
        print(f"experiments.compare: unknown run(s) {bad}", file=sys.stderr)
        return 2
    if not 0 <= a.instance <= 9:
        print(f"experiments.compare: --instance {a.instance}: PX4 takes 0..9", file=sys.stderr)
        return 2
    try:
        run_compare(a.out, names, a.instance, a.estimator, a.rate, a.scenario,
                    px4_speed_factor=a.px4_speed_factor)
    except RuntimeError as e:
        print(f"experiments.compare: {e}", file=sys.stderr)
        return 1
    print((a.out / "table.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
