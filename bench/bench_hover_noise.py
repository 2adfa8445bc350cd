"""How much the closed loop moves at hover and at touchdown, per estimator and controller, and
how the paper's run through the processes tracks on each estimator.

    .venv/bin/python -m bench.bench_hover_noise [--json results/bench/hover_noise.json]
        [--controllers ft,pid,smc] [--estimators ekf,mocap,truth] [--airs calm,wind]
        [--sil processes|inprocess|none] [--no-land] [--ablation]
        [--estimator-params FILE]

Hover: the in-process pair of `bench.bench_exchange` (the real plant and the real autopilot,
no sockets), scenario `hover` (light sensor noise) in calm air and in a light wind (`WIND`:
a 0.2 m/s^2 steady push and 0.2 m/s^2 / 0.1 rad/s^2 RMS gusts, 0.05-1 Hz), the autopilot's
autostart to 1 m. After `SETTLE_S`, over `HOVER_S`: the std of the TRUE roll and pitch (what
the vehicle really does), of the moments u2, u3 the autopilot applies (N m), the fraction of
steps with any moment at its limit, and the std of the true position about its mean. Then a
land command: the fraction of steps with a moment at its limit from the plant's first ground
contact to the disarm (`touchdown_saturated_fraction`), and the time to disarm.
Paper SIL: `experiments.sil.run_sil` (simplant and autopilot as processes, lockstep at 1 kHz)
on each estimator: `sil_rms_position_error_m` over t in [5, 20] s.
Targets (issue #15, ekf in calm air): roll/pitch std <= 0.2 deg, u2/u3 std <= 0.3 N m, no
moment saturation; paper SIL RMS <= 3 cm on ekf, <= 1.5 cm on mocap. A benchmark measures and
prints; it asserts nothing. `--ablation`: the earlier cause analysis (ekf with one part of the
paper's controller switched off, `[ft.ablation]`).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import tempfile
import time
from pathlib import Path

from bench.bench_exchange import build_pair, step_pair

ROOT = Path(__file__).resolve().parents[1]
GAINS = ROOT / "autopilot" / "control" / "gains.toml"
RATE_HZ = 500.0
SETTLE_S = 6.0  # take-off to 1 m and settling
HOVER_S = 8.0  # the measured hover
LAND_TIMEOUT_S = 12.0
MOMENT_MAX_NM = 8.0  # the paper's limit (autopilot/control limits.moment_max)
WIND = """[disturbance]
model = "gust"
force_constant_mps2 = [0.2, 0.0, 0.0]
gust_force_rms_mps2 = [0.2, 0.2, 0.1]
gust_torque_rms_radps2 = [0.1, 0.1, 0.05]
gust_band_hz = [0.05, 1.0]
gust_components = 6
"""
ABLATION_ROWS = (
    ("ekf, no finite-time terms", "finite_time"),
    ("ekf, no RBF network", "network"),
    ("ekf, no observers", "observers"),
)
TARGETS = {
    "ekf_calm_roll_pitch_std_deg_max": 0.2,
    "ekf_calm_u2_u3_std_nm_max": 0.3,
    "ekf_calm_moment_saturated_fraction_max": 0.0,
    "sil_rms_ekf_m_max": 0.03,
    "sil_rms_mocap_m_max": 0.015,
}


def scenario_file(d: Path, air: str) -> Path | str:
    """The hover scenario, or a copy of it in the light wind."""
    if air == "calm":
        return "hover"
    text = (ROOT / "scenarios" / "hover.toml").read_text()
    head, _, rest = text.partition("[disturbance]")
    tail = rest[rest.index("\n[") :] if "\n[" in rest else ""
    f = d / "hover_wind.toml"
    f.write_text(head.replace('name = "hover"', 'name = "hover_wind"') + WIND + tail)
    return f


def _saturated(u) -> bool:
    return max(abs(u[1]), abs(u[2]), abs(u[3])) >= MOMENT_MAX_NM * (1.0 - 1e-9)


def hover(
    estimator: str,
    controller: str,
    air: str,
    ablate: str | None = None,
    estimator_params: Path | None = None,
    land: bool = True,
) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as d:
        dp = Path(d)
        gains = dp / "gains.toml"
        text = GAINS.read_text()
        if ablate is not None:
            text = text.replace(f"{ablate} = true", f"{ablate} = false")
        gains.write_text(text)
        est = f'params = "{estimator_params}"\n' if estimator_params else ""
        params = (f'[estimator]\nname = "{estimator}"\n{est}\n'
                  f'[controller]\nname = "{controller}"\nparams = "{gains}"\n\n'
                  '[flight]\nautostart_trajectory = "hover"\n')  # fmt: skip
        srv, ap, cap = build_pair(dp, zenoh=False, params_toml=params,
                                  scenario=scenario_file(dp, air))  # fmt: skip
        settle, n_hover = round(SETTLE_S * RATE_HZ), round(HOVER_S * RATE_HZ)
        u2, u3, phi, theta, pos, sat = [], [], [], [], [], 0
        touch_steps = touch_sat = 0
        t_land = t_disarm = math.nan
        k = 0
        try:
            for k in range(settle + n_hover):
                step_pair(srv, ap, cap, k)
                if k >= settle:
                    u = ap._u_applied
                    s = srv.state
                    u2.append(u[1])
                    u3.append(u[2])
                    phi.append(s.euler_rad[0])
                    theta.append(s.euler_rad[1])
                    pos.append(s.position_m)
                    sat += _saturated(u)
            if land:
                ok, why = ap.flight.land()
                if not ok:
                    raise RuntimeError(f"{estimator}/{controller}/{air}: land refused: {why}")
                t_land = k / RATE_HZ
                touched = False
                k0 = k + 1
                for k in range(k0, k0 + round(LAND_TIMEOUT_S * RATE_HZ)):
                    step_pair(srv, ap, cap, k)
                    touched = touched or srv.state.on_ground
                    if not ap.flight.armed:
                        t_disarm = k / RATE_HZ
                        break
                    if touched:
                        touch_steps += 1
                        touch_sat += _saturated(ap._u_applied)
        finally:
            ap.close()
    sd = statistics.pstdev
    pos_var = sum(statistics.pvariance([p[i] for p in pos]) for i in range(3))
    return {
        "roll_std_deg": math.degrees(sd(phi)),
        "pitch_std_deg": math.degrees(sd(theta)),
        "u2_std_nm": sd(u2),
        "u3_std_nm": sd(u3),
        "moment_saturated_fraction": sat / len(u2),
        "position_std_m": math.sqrt(pos_var),
        "touchdown_saturated_fraction": touch_sat / touch_steps if touch_steps else math.nan,
        "land_to_disarm_s": t_disarm - t_land,
    }


def sil_paper(estimator: str, controller: str, estimator_params: Path | None = None) -> float:
    """RMS position error (m), t in [5, 20] s, of the paper's run through the processes."""
    from experiments.sil import HERE, run_sil, tracking_metrics

    est = estimator_params or HERE / "estimator_paper.toml"
    with tempfile.TemporaryDirectory() as d:
        params = Path(d) / "paper.toml"
        params.write_text(
            f'[loop]\nrate_hz = 1000.0\n\n[estimator]\nname = "{estimator}"\n'
            f'params = "{est}"\n\n[flight]\nautostart_trajectory = "paper"\n'
        )
        run = run_sil(params=params, rate_hz=1000.0, controller=controller,
                      timeout_s=1800.0)  # fmt: skip
    rms = tracking_metrics(run)["rms_position_error_m"]
    return math.nan if rms is None else float(rms)


def paper_inprocess(estimator: str, controller: str, estimator_params: Path | None = None) -> float:
    """The same run with the in-process pair of bench_exchange (the same plant and autopilot
    objects, no sockets, no processes): on ground truth it gives the processes' 1.02 cm, at a
    fraction of the cost on a loaded machine (`--sil inprocess`)."""
    from experiments.sil import HERE

    est = estimator_params or HERE / "estimator_paper.toml"
    rate = 1000.0
    with tempfile.TemporaryDirectory() as d:
        params = (f'[loop]\nrate_hz = {rate}\n\n[estimator]\nname = "{estimator}"\n'
                  f'params = "{est}"\n\n[controller]\nname = "{controller}"\n\n'
                  '[flight]\nautostart_trajectory = "paper"\n')  # fmt: skip
        srv, ap, cap = build_pair(Path(d), False, rate_hz=rate, params_toml=params,
                                  scenario="paper")  # fmt: skip
        sq = []
        try:
            for k in range(round(20.0 * rate)):
                step_pair(srv, ap, cap, k)
                t = (k + 1) / rate
                if t >= 5.0:
                    x, y, z = srv.state.position_m
                    sq.append((x - math.sin(t)) ** 2 + (y - math.cos(t)) ** 2 + (z + 0.3 * t) ** 2)
        finally:
            ap.close()
    return math.sqrt(sum(sq) / len(sq))


def _fmt(x: float, nd: int = 3) -> str:
    return "nan" if not math.isfinite(x) else f"{x:.{nd}f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, default=ROOT / "results" / "bench" / "hover_noise.json",
                    help="write the figures here (default: %(default)s)")  # fmt: skip
    ap.add_argument("--controllers", default="ft,pid,smc")
    ap.add_argument("--estimators", default="ekf,mocap,truth")
    ap.add_argument("--airs", default="calm,wind")
    ap.add_argument("--sil", choices=("processes", "inprocess", "none"), default="processes",
                    help="the paper's run through the processes (experiments.sil), with the "
                    "in-process pair, or not at all")  # fmt: skip
    ap.add_argument("--no-sil", action="store_true", help="same as --sil none")
    ap.add_argument("--no-land", action="store_true", help="skip the landing after each hover")
    ap.add_argument("--ablation", action="store_true", help="also the ft ablation rows (ekf)")
    ap.add_argument("--estimator-params", type=Path, help="an estimator TOML for every row")
    a = ap.parse_args(argv)
    ctrls, ests, airs = a.controllers.split(","), a.estimators.split(","), a.airs.split(",")
    t0 = time.monotonic()
    rows: list[dict] = []
    head = ("ctrl", "est", "air", "roll sd deg", "pitch sd", "u2 sd N m", "u3 sd", "sat frac",
            "pos sd m", "touch sat", "disarm s")  # fmt: skip
    print(
        "{:5s} {:6s} {:5s} {:>11s} {:>9s} {:>10s} {:>7s} {:>9s} {:>9s} {:>10s} {:>9s}".format(*head)
    )
    for c in ctrls:
        for e in ests:
            for air in airs:
                r = hover(e, c, air, estimator_params=a.estimator_params, land=not a.no_land)
                rows.append({"controller": c, "estimator": e, "air": air, **r})
                print(f"{c:5s} {e:6s} {air:5s} {_fmt(r['roll_std_deg']):>11s} "
                      f"{_fmt(r['pitch_std_deg']):>9s} {_fmt(r['u2_std_nm']):>10s} "
                      f"{_fmt(r['u3_std_nm']):>7s} {_fmt(r['moment_saturated_fraction'], 4):>9s} "
                      f"{_fmt(r['position_std_m'], 4):>9s} "
                      f"{_fmt(r['touchdown_saturated_fraction'], 4):>10s} "
                      f"{_fmt(r['land_to_disarm_s'], 2):>9s}", flush=True)  # fmt: skip
    if a.ablation:
        for label, part in ABLATION_ROWS:
            r = hover("ekf", "ft", "calm", ablate=part, estimator_params=a.estimator_params,
                      land=False)  # fmt: skip
            rows.append({"controller": "ft", "estimator": "ekf", "air": "calm",
                         "ablation": part, **r})  # fmt: skip
            print(f"{label:28s} roll sd {r['roll_std_deg']:.3f} deg, u2 sd {r['u2_std_nm']:.3f}")
    sil: list[dict] = []
    if a.no_sil:
        a.sil = "none"
    if a.sil != "none":
        how = "the processes (lockstep" if a.sil == "processes" else "the in-process pair ("
        print(f"paper through {how} 1 kHz): RMS position error, t in [5, 20] s")
        fly = sil_paper if a.sil == "processes" else paper_inprocess
        for c in ctrls:
            for e in ests:
                rms = fly(e, c, a.estimator_params)
                sil.append({"controller": c, "estimator": e, "sil_rms_position_error_m": rms})
                print(f"  {c:5s} {e:6s} {rms * 100:6.2f} cm", flush=True)
    print(f"({time.monotonic() - t0:.0f} s)")
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        out = {"command": "python -m bench.bench_hover_noise --json " + str(a.json),
               "settle_s": SETTLE_S, "hover_s": HOVER_S, "wind": WIND, "targets": TARGETS,
               "hover": rows, "sil": a.sil, "sil_paper": sil}  # fmt: skip
        a.json.write_text(json.dumps(out, indent=2, allow_nan=True) + "\n")
        print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
