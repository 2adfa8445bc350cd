"""Scenarios say everything: per-axis amplitude, frequency and phase of D_t and D_tau (the
scalar shorthand still works), a [reference] table, a vehicle per scenario; bad values are
refused naming file, key and problem."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from autopilot.trajectory.shapes import Step
from experiments.closed_loop import scenario_reference
from quadsil.tomlconfig import ConfigError
from simplant.config import DisturbanceParams, load_scenario, load_vehicle
from simplant.disturbances import PaperDisturbance
from simplant.plant import Plant

ROOT = Path(__file__).resolve().parents[2]


def test_shorthand_is_the_papers_sin_t():
    d = PaperDisturbance(DisturbanceParams())
    for t in (0.0, 0.7, 3.1):
        ft, fr = d(t)
        assert ft == pytest.approx((math.sin(t),) * 3, abs=1e-15)
        assert fr == pytest.approx((4 * math.sin(t),) * 3, abs=1e-15)


def test_per_axis_frequency_and_phase_for_each_disturbance():
    p = DisturbanceParams(
        force_amplitude_mps2=(1.0, 2.0, 3.0),
        force_omega_radps=(1.0, 2.0, 0.5),
        force_phase_rad=(0.0, 0.3, 1.0),
        torque_amplitude_radps2=(4.0, 5.0, 6.0),
        torque_omega_radps=(3.0, 0.2, 1.5),
        # torque phases left out: the scalar shorthand phase_rad for all three
        phase_rad=0.25,
    )
    ft, fr = PaperDisturbance(p)(2.0)
    assert ft == pytest.approx(
        (math.sin(2.0), 2 * math.sin(4.0 + 0.3), 3 * math.sin(1.0 + 1.0)), abs=1e-12
    )
    assert fr == pytest.approx(
        (4 * math.sin(6.0 + 0.25), 5 * math.sin(0.4 + 0.25), 6 * math.sin(3.0 + 0.25)), abs=1e-12
    )


def test_step_hover_reference_and_scenario_vehicle():
    sc = load_scenario("step_hover")
    traj = scenario_reference(sc)
    assert isinstance(traj, Step)
    assert traj.sample(0.5).position_m == pytest.approx((0.0, 0.0, 1.0))
    assert traj.sample(1.5).position_m == pytest.approx((1.5, -1.0, 2.0))
    heavy = Plant.from_files(scenario="heavy")
    assert heavy.vehicle.thrust_max_n == 10.8 and heavy.vehicle.mass_kg == 0.96
    # an explicit vehicle overrides the scenario's
    assert Plant.from_files(vehicle="default", scenario="heavy").vehicle.thrust_max_n == 9.0


@pytest.mark.parametrize("path", sorted((ROOT / "simplant" / "vehicles").glob("*.toml")))
def test_every_vehicle_file_loads(path):
    v = load_vehicle(path)
    # every shipped vehicle can hover (masses within the thrust margin)
    assert v.thrust_max_n > 1.02 * v.mass_kg * v.gravity_mps2


@pytest.mark.parametrize(
    "text, key, problem",
    [
        ("[disturbance]\nforce_omega_radps = [1.0, 2.0]\n", "disturbance.force_omega_radps",
         "expected 3 values"),
        ("[disturbance]\ntorque_omega_radps = [1.0, -2.0, 1.0]\n",
         "disturbance.torque_omega_radps", "must be >= 0"),
        ("[disturbance]\nforce_phase_rad = [0.0, nan, 0.0]\n", "disturbance.force_phase_rad",
         "finite"),
        ('[reference]\ntrajectory = "zigzag"\n', "reference.trajectory", "unknown trajectory"),
        ('[reference]\ntrajectory = "step"\nparams = { speed = 3.0 }\n', "reference.params",
         "speed"),
        ('[reference]\ntrajectori = "step"\n', "reference.trajectori", "unknown key"),
        ('[reference]\nparams = 3\n', "reference", "expected a table"),
    ],
)  # fmt: skip
def test_bad_scenario_keys_name_file_key_problem(tmp_path, text, key, problem):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as e:
        scenario_reference(load_scenario(p), str(p))
    assert e.value.source == str(p) and e.value.key == key and problem in e.value.problem


def test_missing_scenario_vehicle_is_a_clear_error(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('vehicle = "no_such_vehicle"\n')
    with pytest.raises(ConfigError, match=r"vehicle: .no_such_vehicle.: .*file not found"):
        Plant.from_files(scenario=p)
