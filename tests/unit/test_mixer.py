"""quadsil/mixer.py: the quad-x allocation both stacks use (autopilot --mixer, simplant's
quad_x motors): a round trip through the plant's motor model, PX4's saturation priority,
and the vehicle file's validation. Tolerances: the round trip is exact algebra (1e-9 N);
the priority cases are checked against the bounds they must hit exactly."""

from __future__ import annotations

import dataclasses
import random
from pathlib import Path

import pytest

from quadsil.mixer import (
    YAW_MARGIN,
    Mixer,
    MixerParams,
    command_for_relative_thrust,
    load_mixer_params,
    relative_thrust,
    wrench_from_thrusts,
)
from simplant.config import load_vehicle
from simplant.hil.actuators import motor_params
from simplant.motors import QuadXMotors

ROOT = Path(__file__).resolve().parents[2]
QUAD_X = ROOT / "simplant" / "vehicles" / "quad_x.toml"
MIX = Mixer(load_mixer_params(QUAD_X))
TMAX = MIX.p.motor_thrust_max_n
HOVER_N = 0.8 * 9.81


def test_the_vehicle_file_gives_simplant_s_motor_model_s_parameters():
    p, q = MIX.p, motor_params(load_vehicle("quad_x"))
    assert (p.arm_length_m, p.motor_thrust_max_n, p.yaw_moment_m, p.thrust_curve_factor) == (
        q.arm_length_m, q.motor_thrust_max_n, q.yaw_moment_m, q.thrust_curve_factor)  # fmt: skip


@pytest.mark.parametrize("curve", [0.0, 0.3, 1.0])
def test_command_inverts_the_thrust_curve(curve):
    for r in (0.0, 0.1, 0.5, 0.872, 1.0):
        assert relative_thrust(command_for_relative_thrust(r, curve), curve) == pytest.approx(r)


def test_round_trip_through_simplant_s_motor_model_inside_the_motors_reach():
    """wrench -> commands (autopilot) -> simplant's QuadXMotors (no lag) -> the same wrench."""
    lagless = dataclasses.replace(motor_params(load_vehicle("quad_x")), time_constant_s=0.0)
    plant = QuadXMotors(lagless)
    rng = random.Random(16)
    for _ in range(200):
        thrusts = [rng.uniform(0.05, TMAX - 0.05) for _ in range(4)]
        u = wrench_from_thrusts(thrusts, MIX.rotors, MIX.p.arm_length_m)
        assert MIX.thrusts(u) == pytest.approx(thrusts, abs=1e-9)
        back = plant.step(MIX.commands(u), 0.001)
        assert back == pytest.approx(u, abs=1e-9)


def test_at_hover_yaw_gives_way_and_takes_thrust_only_within_px4_s_margin():
    """The paper's 0.075 N m yaw at hover: beyond the ~0.058 N m the motors have there without
    touching thrust; as PX4, yaw keeps up to 15 % of a motor's range above full thrust and the
    thrust is lowered for it; roll and pitch are untouched. A larger demand is cut."""
    margin_yaw = 4 * (TMAX - HOVER_N / 4) * MIX.p.yaw_moment_m
    assert margin_yaw == pytest.approx(0.0576, abs=1e-3)
    for yaw in (0.075, 0.5):
        u = (HOVER_N, 0.0, 0.0, yaw)
        t = MIX.thrusts(u)
        got = MIX.achieved(u)
        assert all(0.0 <= x <= TMAX for x in t) and max(t) == pytest.approx(TMAX)
        assert got[1] == pytest.approx(0.0, abs=1e-12) and got[2] == pytest.approx(0.0, abs=1e-12)
        assert got[0] < HOVER_N  # thrust paid for the yaw
        assert got[0] >= HOVER_N - 4 * YAW_MARGIN * TMAX - 1e-9
    assert MIX.achieved((HOVER_N, 0, 0, 0.5))[3] < 0.5  # cut
    small = MIX.achieved((HOVER_N, 0.1, -0.1, 0.03))  # within reach: exact
    assert small == pytest.approx((HOVER_N, 0.1, -0.1, 0.03), abs=1e-9)


def test_roll_and_pitch_before_yaw_and_thrust_is_only_ever_lowered():
    # full thrust + roll: thrust lowered, roll kept whole
    got = MIX.achieved((9.0, 0.5, 0.0, 0.0))
    assert got[1] == pytest.approx(0.5) and got[0] < 9.0
    # little thrust + a large roll: thrust is never raised to make room; roll shrinks
    got = MIX.achieved((0.5, 2.0, 0.0, 0.0))
    assert got[0] == pytest.approx(0.5) and 0.0 < got[1] < 2.0
    # roll + pitch + yaw beyond reach: roll and pitch whole, yaw what is left
    got = MIX.achieved((HOVER_N, 0.3, -0.2, 0.5))
    assert got[1:3] == pytest.approx((0.3, -0.2)) and got[3] < 0.5
    # every output a valid motor command
    for u in ((100.0, 50.0, -50.0, 50.0), (-5.0, 0.0, 0.0, 0.0), (HOVER_N, -8.0, 8.0, -8.0)):
        assert all(0.0 <= c <= 1.0 for c in MIX.commands(u))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("arm_length_m = 0.2\n[actuators]\nmode = 'wrench'\n", "actuators.mode: expected 'quad_x'"),
        ("arm_length_m = 0.2\n[actuators]\nmode = 'quad_x'\nyaw_moment_m = 0.05\n"
         "thrust_curve_factor = 0.0\n", "actuators.motor_thrust_max_n: expected a finite"),
        ("arm_length_m = -1\n[actuators]\nmode = 'quad_x'\nmotor_thrust_max_n = 2.25\n"
         "yaw_moment_m = 0.05\nthrust_curve_factor = 0.0\n", "arm_length_m: must be > 0"),
        ("arm_length_m = [\n", "not valid TOML"),
    ],
)  # fmt: skip
def test_a_bad_vehicle_file_names_file_key_and_problem(tmp_path, text, message):
    f = tmp_path / "v.toml"
    f.write_text(text)
    with pytest.raises(ValueError, match=None) as e:
        load_mixer_params(f)
    assert str(f) in str(e.value) and message in str(e.value), str(e.value)
    with pytest.raises(ValueError, match="cannot read"):
        load_mixer_params(tmp_path / "missing.toml")


def test_default_params_are_the_paper_vehicle_s():
    assert MixerParams() == MIX.p
