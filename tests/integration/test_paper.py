"""The paper's study end to end (in process): the finite-time controller reaches the accuracy
a faithful implementation achieves, the limits are physics, the outputs are complete."""

from __future__ import annotations

import json
import math

import pytest

from autopilot.control.params import load_params
from experiments.closed_loop import run_scenario
from experiments.metrics import compute_metrics
from experiments.paper import ablation_params, run_study

KEYS = {
    "rms_position_error_m",
    "max_tilt_deg",
    "altitude_loss_m",
    "max_position_error_m",
    "settling_time_s",
    "thrust_saturated_fraction",
    "max_applied_thrust_n",
    "max_applied_moment",
    "observer_rms_error",
    "diverged",
}


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    # the four main runs on one in-process worker (no worker processes to start)
    metrics = run_study(out, extras=False, save_runs=False, workers=1, processes=False)
    return out, metrics


def test_outputs_are_complete(study):
    out, _ = study
    m = json.loads((out / "metrics.json").read_text())
    for name in ("ft", "ft_tuned", "pid", "smc"):
        assert set(m[name]) >= KEYS, name
        assert len(m[name]["max_applied_moment"]) == 3
    assert (out / "table.md").read_text().startswith("# The paper's comparison")
    for png in (
        "tracking",
        "attitude",
        "error_norm",
        "inputs_ft",
        "inputs_pid",
        "inputs_smc",
        "observer",
    ):
        assert (out / f"{png}.png").stat().st_size > 10_000


def test_finite_time_controller_reaches_the_papers_accuracy(study):
    ft = study[1]["ft"]
    assert not ft["diverged"]
    assert ft["rms_position_error_m"] <= 0.015
    assert ft["settling_time_s"] is not None and ft["settling_time_s"] < 3.0
    assert ft["max_applied_thrust_n"] <= 9.0 and max(ft["max_applied_moment"]) <= 8.0
    assert ft["applied_within_limits"]


def test_observers_lag_the_lumped_disturbance_as_their_gain_predicts(study):
    """D_hat is a first-order filter of the lumped disturbance with bandwidth L. For the
    paper's sin t on three axes, the error amplitude per axis is A / sqrt(1 + (L/w)^2), so the
    RMS of its norm is A sqrt(3/2) / sqrt(1 + L^2): 0.240 m/s^2 (L = 5, A = 1) and
    0.163 rad/s^2 (L = 30, A = 4). The uncertainty terms add a little; 15 % margin."""
    o = study[1]["ft"]["observer_rms_error"]
    pos = 1.0 * math.sqrt(1.5) / math.sqrt(1 + 25)
    att = 4.0 * math.sqrt(1.5) / math.sqrt(1 + 900)
    assert o["position_mps2"] == pytest.approx(pos, rel=0.15)
    assert o["attitude_radps2"] == pytest.approx(att, rel=0.15)


def test_baselines_fly_the_same_scenario(study):
    for name in ("pid", "smc"):
        m = study[1][name]
        assert not m["diverged"] and m["applied_within_limits"]
        assert m["observer_rms_error"] is None


def test_a_vehicle_heavier_than_the_thrust_limit_fails():
    """m = 1.0 kg needs 9.81 N to hover; 9 N is the limit: it must fall away, not fly."""
    m = compute_metrics(run_scenario("ft", scenario="paper", mass_kg=1.0, duration_s=10.0))
    assert m["diverged"]
    assert m["thrust_saturated_fraction"] > 0.5
    assert m["final_position_error_m"] > 5.0  # (9.81 - 9) / 1.0 m/s^2 over 10 s: ~40 m


def test_disturbance_observers_matter():
    p = ablation_params(load_params(), observers=False)
    off = compute_metrics(run_scenario("ft", scenario="paper", params=p, duration_s=12.0))
    on = compute_metrics(run_scenario("ft", scenario="paper", duration_s=12.0))
    assert off["rms_position_error_m"] > 3.0 * on["rms_position_error_m"]
