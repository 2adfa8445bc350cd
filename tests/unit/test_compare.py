"""`make compare`'s parts that need no PX4: a plant log into metrics and figures' RunResult,
the table (best marked among the runs that flew, every win by another than ft said), the
PX4 reference in PX4's own frame, and the reference's start."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.trajectory import make_trajectory
from experiments.compare import render_table, run_result
from experiments.compare_px4 import TIME_ORIGIN_S, paper_setpoints, reference_start
from experiments.sil import SilRun, tracking_metrics
from quadsil.frames import GeoOrigin


def _log(offset_m: float, n: int = 2001, dt: float = 0.01) -> dict[str, np.ndarray]:
    """A plant log that flies the paper's reference exactly, `offset_m` east of it."""
    t = np.arange(n) * dt
    ref = np.array([make_trajectory("paper").sample(float(x)).position_m for x in t])
    z = np.zeros(n)
    cols = {"t_s": t, "x_m": ref[:, 0] + offset_m, "y_m": ref[:, 1], "z_m": ref[:, 2]}
    for k in ("vx_mps", "vy_mps", "vz_mps", "phi_rad", "psi_rad", "u2_cmd", "u3_cmd",
              "u4_cmd", "u2_app", "u3_app", "u4_app"):  # fmt: skip
        cols[k] = z
    cols["theta_rad"] = np.full(n, math.radians(10.0))
    cols["u1_cmd"] = cols["u1_app"] = np.where(t < 5.0, 9.0, 8.0)  # at the limit 1/4 of the time
    return cols


def test_a_plant_log_gives_the_papers_metrics_and_a_run_for_the_figures():
    log = _log(0.05)
    m = tracking_metrics(SilRun(log, 1.0, "", ""), make_trajectory("paper"), 9.0)
    assert m["rms_position_error_m"] == pytest.approx(0.05, abs=1e-9)
    assert m["max_position_error_m"] == pytest.approx(0.05, abs=1e-9)
    assert m["settling_time_s"] == 0.0 and not m["diverged"]
    assert m["max_tilt_deg"] == pytest.approx(10.0)
    assert m["thrust_saturated_fraction"] == pytest.approx(500 / 2001)
    r = run_result("px4", log, make_trajectory("paper"), {"scenario": "paper"})
    assert r.position_error_m == pytest.approx(np.full(2001, 0.05))
    assert r.ref_yaw_rad[0] == pytest.approx(math.radians(60.0))
    assert r.u_applied.shape == (2001, 4)


def _m(rms: float, diverged: bool = False, **kw) -> dict:
    return {"rms_position_error_m": rms, "max_position_error_m": 2 * rms, "settling_time_s": 1.0,
            "max_tilt_deg": 20.0, "thrust_saturated_fraction": 0.0, "altitude_loss_m": 0.0,
            "diverged": diverged, "autopilot": kw.get("autopilot", "quadsil")}  # fmt: skip


def test_the_table_marks_the_best_that_flew_and_says_who_beats_ft():
    metrics = {"ft": _m(0.06), "pid": _m(0.01, diverged=True), "smc": _m(0.10),
               "px4": _m(0.04, autopilot="PX4"), "px4_tuned": {"skipped": "PX4 SITL not found"}}
    text = render_table(metrics)
    head = text.splitlines()[0]
    assert head == "| | ft | pid | smc | px4 |"  # the skipped run is a note, not a column
    rms = next(line for line in text.splitlines() if line.startswith("| RMS"))
    assert rms.split(" | ")[1:] == ["6.00 cm", "1.00 cm", "10.00 cm", "**4.00 cm** |"]
    assert "`pid` diverged" in text  # its 1 cm is not the best: it did not fly the scenario
    assert "RMS position error, t in [5, 20] s: best is `px4`" in text
    assert "`px4_tuned` was not run: PX4 SITL not found" in text
    assert "| autopilot | quadsil | quadsil | quadsil | PX4 |" in text


def test_the_reference_reaches_px4_in_its_own_frame():
    """A reference point in the plant's frame, sent through PX4's EKF2 origin: where the
    origin is 1 m north and 0.5 m east of home (a GPS fix off), the setpoint is that much
    less; yaw 60 deg ENU (from east) is 30 deg NED (from north)."""
    home = GeoOrigin()
    lat, lon, alt = home.ned_to_geodetic(1.0, 0.5, -0.2)
    sp, local_ned = paper_setpoints(home, GeoOrigin(lat, lon, alt))
    s0 = sp(0.0)  # xi_d(0) = (0, 1, 0) ENU = (1, 0, 0) NED about home
    assert s0.position_ned_m == pytest.approx((0.0, -0.5, 0.2), abs=1e-6)
    assert s0.velocity_ned_mps == pytest.approx((0.0, 1.0, 0.3))  # (1, 0, -0.3) ENU
    assert s0.yaw_ned_rad == pytest.approx(math.radians(30.0))
    assert local_ned((2.0, 1.0, 0.0)) == pytest.approx((0.0, 1.5, 0.2), abs=1e-6)


def test_the_reference_starts_with_the_disturbances_or_not_at_all():
    start_at = reference_start(30.0)
    assert start_at(12.0) == TIME_ORIGIN_S + 30.0
    with pytest.raises(RuntimeError, match="after the disturbances started"):
        start_at(TIME_ORIGIN_S + 30.5)


def test_paper_px4_is_the_papers_scenario_with_its_disturbance_from_30_s():
    from experiments.compare_px4 import SCENARIO
    from simplant.config import load_scenario
    from simplant.disturbances import make_disturbance

    sc, paper = load_scenario(SCENARIO), load_scenario("paper")
    assert sc.uncertainty == paper.uncertainty and sc.sensors == paper.sensors
    assert sc.home == paper.home and sc.ground.enabled
    d = make_disturbance(sc.disturbance, np.random.default_rng(0))
    p = make_disturbance(paper.disturbance, np.random.default_rng(0))
    assert d(29.9) == ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    for tau in (0.0, 1.3, 4.0):
        assert np.allclose(d(30.0 + tau), p(tau), rtol=0, atol=1e-12)
    assert np.max(np.abs(d(31.3))) > 3.0  # and it is on (4 sin 1.3 rad/s^2)


def test_a_wrench_is_within_the_motors_reach_or_not():
    """Hover (7.85 N, no moment) is; hover with the yaw moment the paper's D_tau,psi needs
    (J 4 rad/s^2 = 0.063 N m, more than 0.05 x 4 x (2.25 - 7.85 / 4) = 0.0575) is not, nor a
    thrust above 4 x 2.25 N; 9 N with no moment is the limit itself."""
    from experiments.compare import quad_x_feasible_fraction

    u = np.array([[7.85, 0, 0, 0], [7.85, 0, 0, 0.063], [9.2, 0, 0, 0], [9.0, 0, 0, 0],
                  [7.85, 0.2, -0.2, 0.01]])  # fmt: skip
    assert quad_x_feasible_fraction(u) == pytest.approx(3 / 5)
    assert quad_x_feasible_fraction(u[1:3]) == 0.0


def test_the_calm_variant_differs_from_the_paper_only_by_its_disturbances():
    from dataclasses import replace

    from experiments.compare import VARIANTS
    from simplant.config import load_scenario

    for name, (quadsil, px4) in VARIANTS.items():
        if name == "paper":
            continue
        for calm, base in ((quadsil, "paper"), (px4, VARIANTS["paper"][1])):
            c, b = load_scenario(calm), load_scenario(base)
            assert c.disturbance.model == "off"
            assert c.disturbance.start_s == b.disturbance.start_s  # the same reference start
            same = replace(c, name=b.name, description=b.description, disturbance=b.disturbance)
            assert same == b


def test_a_table_of_runs_that_were_all_skipped_says_why_and_nothing_else():
    assert render_table({"px4": {"skipped": "PX4 SITL not found"}}) == (
        "- `px4` was not run: PX4 SITL not found\n"
    )


def test_a_bad_px4_speed_factor_is_refused_before_anything_flies(capsys) -> None:
    from experiments import compare

    for bad in ("x", "0", "-1"):
        assert compare.main(["--px4-speed-factor", bad, "--only", "px4"]) == 2
        assert "--px4-speed-factor" in capsys.readouterr().err
