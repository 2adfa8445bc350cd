"""The quad_x motor model (simplant.motors) and the PX4 parameters generated from it.

The signs are checked against the physics (more thrust on the left rolls right, in front
pitches up, on the CCW rotors yaws right) and against PX4's own allocation model built from
the generated CA_ROTOR* parameters, so the plant and PX4 cannot disagree on a motor.
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from groundstation.sitl_px4 import PARAMS_FILE, read_params
from simplant import motors, px4params
from simplant.config import load_vehicle
from simplant.hil.actuators import ActuatorInterpreter, decode_motor_commands

VEHICLE = load_vehicle("quad_x")
P = motors.MotorParams(arm_length_m=0.2, motor_thrust_max_n=2.25, yaw_moment_m=0.05)
ROTORS = motors.quad_x_rotors(0.2, 0.05)
HOVER = 0.8 * 9.81 / 9.0


def wrench(*thrusts):
    return motors.wrench_from_thrusts(thrusts, ROTORS, 0.2)


def test_equal_thrusts_give_pure_collective_thrust():
    u = wrench(2.0, 2.0, 2.0, 2.0)
    assert u[0] == pytest.approx(8.0)
    assert u[1:] == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


def test_signs_follow_the_physics():
    d = 0.1  # N more on some motors (1 FR CCW, 2 RL CCW, 3 FL CW, 4 RR CW)
    c = 0.2 / math.sqrt(2.0)
    left = wrench(0, d, d, 0)  # left side up: roll right = +x (FLU and FRD alike)
    assert left[1] == pytest.approx(2 * d * c / 0.2)
    front = wrench(d, 0, d, 0)  # nose up: negative about FLU y (left)
    assert front[2] == pytest.approx(-2 * d * c / 0.2)
    ccw = wrench(d, d, 0, 0)  # CCW rotors' drag turns the body CW seen from above: yaw right
    assert ccw[3] == pytest.approx(-2 * d * 0.05)  # = negative about FLU z (up)
    assert left[2:] == pytest.approx((0, 0), abs=1e-12)


def test_px4_allocation_from_the_generated_parameters_agrees():
    """PX4: per rotor, moment = CT (p x axis) - CT KM axis, axis = (0, 0, -1), FRD."""
    prm = {k: float(v) for k, v in read_params(PARAMS_FILE).items()}
    for i in range(4):
        px, py, km = (prm[f"CA_ROTOR{i}_{k}"] for k in ("PX", "PY", "KM"))
        t = [0.0] * 4
        t[i] = 1.0
        u = wrench(*t)
        tau_px4 = (-py, px, km)  # (p x (0,0,-1)) - KM (0,0,-1), for unit thrust
        tau_plant_frd = (u[1] * 0.2, -u[2] * 0.2, -u[3])
        assert tau_plant_frd == pytest.approx(tau_px4, abs=1e-4), f"motor {i + 1}"


def test_hover_command_holds_the_weight():
    m = motors.QuadXMotors(P)
    u = m.step([HOVER] * 4, 0.004)
    assert u[0] == pytest.approx(0.8 * 9.81)
    assert px4params.hover_command(VEHICLE) == pytest.approx(HOVER)


def test_thrust_curve_inverts_for_the_hover_parameter():
    f = 0.6
    v = replace(VEHICLE, actuators=replace(VEHICLE.actuators, thrust_curve_factor=f))
    u = px4params.hover_command(v)
    assert motors.relative_thrust(u, f) == pytest.approx(HOVER)


def test_first_order_lag_keeps_the_impulse():
    tau, dt = 0.005, 0.004
    mean, end = motors.lag_mean(1.0, 0.0, dt, tau)
    # mean over the step = integral / dt of 1 - exp(-t/tau)
    assert mean == pytest.approx(1.0 - tau / dt * (1.0 - math.exp(-dt / tau)))
    assert end == pytest.approx(1.0 - math.exp(-dt / tau))
    assert motors.lag_mean(1.0, 0.0, dt, 0.0) == (1.0, 1.0)


def test_motor_commands_out_of_range_or_nan_are_rejected_and_the_last_ones_held():
    class Msg:
        def __init__(self, c, mode=129):
            self.controls = [*c, *[0.0] * 12]
            self.mode, self.flags, self.time_usec = mode, 1, 4000

    no_lag = replace(VEHICLE, actuators=replace(VEHICLE.actuators, time_constant_s=0.0))
    ai = ActuatorInterpreter("quad_x", no_lag)
    good = decode_motor_commands(Msg([HOVER] * 4))
    assert not good.rejected and good.motors == pytest.approx((HOVER,) * 4)
    u_good, armed = ai.step_inputs(good, 0.004)
    assert armed
    for bad in ([math.nan, 0.5, 0.5, 0.5], [1.5, 0.5, 0.5, 0.5], [-0.2, 0.5, 0.5, 0.5],
                [math.inf, 0.5, 0.5, 0.5]):  # fmt: skip
        a = decode_motor_commands(Msg(bad))
        assert a.rejected and a.motors is None
        assert ai.step_inputs(a, 0.004)[0] == pytest.approx(u_good)  # held, not applied
    assert decode_motor_commands(Msg([math.nan, 0, 0, 0])).nonfinite == 1
    # disarmed: zero, whatever the commands
    assert ai.step_inputs(decode_motor_commands(Msg([1.0] * 4, mode=1)), 0.004)[0] == (0, 0, 0, 0)


def test_the_shipped_px4_parameters_are_the_generators_output():
    text = px4params.render(VEHICLE, "simplant/vehicles/quad_x.toml")
    assert PARAMS_FILE.read_text() == text, "regenerate: python -m simplant.px4params"
    prm = read_params(PARAMS_FILE)
    assert float(prm["MPC_THR_HOVER"]) == pytest.approx(HOVER, abs=5e-4)
    assert prm["CA_ROTOR2_KM"] == "-0.05"


def test_px4_parameters_need_a_quad_x_vehicle():
    with pytest.raises(ValueError, match="quad_x"):
        px4params.px4_parameters(load_vehicle(None))


def test_parameter_file_errors_name_file_and_line(tmp_path):
    f = tmp_path / "bad.params"
    f.write_text("# ok\nMPC_THR_HOVER=0.5\nnot a parameter\n")
    with pytest.raises(ValueError, match=r"bad.params:3: expected NAME=value"):
        read_params(f)


def test_px4_missing_names_both_places(tmp_path, monkeypatch):
    from groundstation import sitl_px4

    monkeypatch.setenv("QUADSIL_PEERS", str(tmp_path / "nowhere"))
    monkeypatch.setattr(sitl_px4, "REPO_DIR", tmp_path / "repo")
    with pytest.raises(sitl_px4.Px4Missing) as e:
        sitl_px4.find_peers()
    msg = str(e.value)
    assert str(tmp_path / "nowhere") in msg and str(tmp_path / "shared" / "peers") in msg
    with pytest.raises(sitl_px4.Px4Missing):  # before anything is started
        sitl_px4.Px4Sitl(sitl_px4.Px4SitlConfig(log_dir=tmp_path / "run")).start()
    assert not (tmp_path / "run" / "simplant.log").exists()
