"""Vehicle and scenario files: shipped files load and match the defaults; bad files are
rejected with 'file: key: problem'."""

from __future__ import annotations

from pathlib import Path

import pytest

from quadsil.tomlconfig import ConfigError
from simplant import config
from simplant.config import Scenario, VehicleParams, load_scenario, load_vehicle
from simplant.plant import Plant

ROOT = Path(__file__).resolve().parents[2]


def test_packaged_defaults_are_the_paper():
    v = load_vehicle()
    assert v == VehicleParams()
    assert (v.mass_kg, v.inertia_kgm2, v.arm_length_m, v.gravity_mps2) == (
        0.8,
        (0.01567, 0.01567, 0.01567),
        0.2,
        9.81,
    )
    assert (v.thrust_max_n, v.moment_max, v.kinematics) == (9.0, 8.0, "paper")
    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    assert sc == Scenario() == load_scenario(None)
    assert sc.initial.position_m == (2.0, 1.0, 0.0) and not sc.ground.enabled
    assert sc.disturbance.model == "paper" and sc.uncertainty.enabled


@pytest.mark.parametrize("path", sorted((ROOT / "scenarios").glob("*.toml")), ids=lambda p: p.name)
def test_every_shipped_scenario_loads_and_steps(path):
    p = Plant.from_files(scenario=path, seed=1)
    p.step((7.848, 0.0, 0.0, 0.0), 0.004)
    assert p.sample_sensors().imu.time_usec == 4000


def test_bare_names_resolve_to_shipped_files():
    assert load_scenario("hover").ground.enabled
    assert load_scenario("hover").initial.position_m == (0.0, 0.0, 0.0)
    assert load_vehicle("rigid_body").kinematics == "rigid_body"
    assert config.resolve("hover", "scenario") == config.SCENARIOS_DIR / "hover.toml"


def _bad(tmp_path: Path, text: str, name: str = "bad.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "text, key, problem",
    [
        ("mass_kg = 0.8\nmas_kg = 1.0\n", "mas_kg", "unknown key"),
        ('mass_kg = "heavy"\n', "mass_kg", "expected a number"),
        ("mass_kg = -0.8\n", "mass_kg", "must be > 0"),
        ("mass_kg = nan\n", "mass_kg", "finite"),
        ("inertia_kgm2 = [0.01, 0.01]\n", "inertia_kgm2", "expected 3 values"),
        ("inertia_kgm2 = [0.01, 0.0, 0.01]\n", "inertia_kgm2[1]", "must be > 0"),
        ('kinematics = "quaternion"\n', "kinematics", "not one of"),
        ("mass_kg = [\n", "<top>", "not valid TOML"),
    ],
)
def test_bad_vehicle_files_name_file_key_problem(tmp_path, text, key, problem):
    path = _bad(tmp_path, text, "vehicle.toml")
    with pytest.raises(ConfigError) as ei:
        load_vehicle(path)
    msg = str(ei.value)
    assert msg.startswith(f"{path}: {key}: "), msg
    assert problem in msg


@pytest.mark.parametrize(
    "text, key, problem",
    [
        ("[initial]\nposition = [0, 0, 0]\n", "initial.position", "unknown key"),
        ("[initial]\nposition_m = [0, 0]\n", "initial.position_m", "expected 3 values"),
        ('[initial]\nposition_m = [0, "a", 0]\n', "initial.position_m[1]", "expected a number"),
        ("[initial]\neuler_deg = [95, 0, 0]\n", "initial", "within (-90, 90)"),
        ('[disturbance]\nmodel = "hurricane"\n', "disturbance.model", "not one of"),
        ("[disturbance]\ngust_band_hz = [3.0, 1.0]\n", "disturbance", "above highest"),
        ("[sensors]\ngps_rate_hz = 0\n", "sensors.gps_rate_hz", "must be > 0"),
        ("[sensors]\ngps_delay_s = -0.1\n", "sensors.gps_delay_s", "must be >= 0"),
        ("[ground]\nenabled = 1\n", "ground.enabled", "expected true or false"),
        ("physics_rate_hz = inf\n", "physics_rate_hz", "finite"),
        ("duration_s = -1\n", "duration_s", "must be > 0"),
        ("ground = 3\n", "ground", "expected a table"),
        (
            "[ground]\nenabled = true\n[initial]\nposition_m = [0, 0, -1]\n",
            "<top>",
            "below the ground",
        ),
    ],
)
def test_bad_scenario_files_name_file_key_problem(tmp_path, text, key, problem):
    path = _bad(tmp_path, text, "scenario.toml")
    with pytest.raises(ConfigError) as ei:
        load_scenario(path)
    msg = str(ei.value)
    assert msg.startswith(f"{path}: {key}: "), msg
    assert problem in msg
    with pytest.raises(ConfigError):
        Plant.from_files(scenario=path)


def test_missing_files(tmp_path):
    missing = tmp_path / "nope.toml"
    with pytest.raises(ConfigError, match=r"packaged scenarios: .*hover") as ei:
        load_scenario(missing)
    assert str(ei.value).startswith(str(missing))
    with pytest.raises(ConfigError, match=r"not found|no such"):
        Plant.from_files(vehicle=tmp_path / "nope_vehicle.toml")
    with pytest.raises(ConfigError, match=r"packaged scenarios: .*paper"):
        load_scenario("no_such_scenario_name")


def test_plant_rejects_bad_physics_rate():
    with pytest.raises(ValueError):
        Plant(physics_rate_hz=0.0)
    with pytest.raises(ValueError):
        Plant(physics_rate_hz=float("nan"))


def test_docs_parameter_tables_match_the_code():
    text = (ROOT / "docs" / "model.md").read_text()
    begin, end = "<!-- params:begin -->\n", "<!-- params:end -->"
    assert begin in text and end in text
    shown = text.split(begin, 1)[1].split(end, 1)[0]
    assert shown == config.markdown_tables(), "regenerate with: python -m simplant.config"
