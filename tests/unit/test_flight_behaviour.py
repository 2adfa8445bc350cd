"""Flight behaviour a PX4 user expects (issue 14): arming refusals say why, RTL climbs to
RTL_RETURN_ALT first, the land reference stops at the ground, MPC_TILTMAX_AIR = 0 is not
"no limit". Pure flight logic and parameter store: no sockets."""

from __future__ import annotations

import pytest

from autopilot.control.params import load_params as load_control
from autopilot.flight.logic import LANDED_ON_GROUND, FlightLogic
from autopilot.flight.preflight import HeightSettle
from autopilot.mavlink.params_server import ParamStore
from autopilot.params import FlightParams, load_params
from autopilot.types import VehicleState
from quadsil.tomlconfig import ConfigError

DT = 0.01


def _logic(**kw) -> FlightLogic:
    return FlightLogic(FlightParams(**kw), hover_thrust_n=0.8 * 9.81)


def _fly(fl: FlightLogic, t0: float, t1: float, trace: list | None = None) -> float:
    """Perfect tracking: the state is the reference of the tick before."""
    t, state = t0, VehicleState(position_m=fl.reference.position_m)
    while t < t1:
        r = fl.update(t, state, 7.85).reference
        if trace is not None:
            trace.append((t, fl.mode, r.position_m))
        state = VehicleState(position_m=r.position_m, velocity_mps=r.velocity_mps)
        t += DT
    return t


def _airborne_at(fl: FlightLogic, ground_z: float, target: tuple[float, float, float]) -> float:
    fl.update(0.0, VehicleState(position_m=(0.0, 0.0, ground_z)), 0.0)
    assert fl.arm(True)[0] and fl.takeoff(target[2])[0]
    t = _fly(fl, DT, 30.0)
    assert fl.goto(target, None)[0]
    return _fly(fl, t, t + 30.0)


def test_refused_arm_says_preflight_fail_with_the_estimators_reason() -> None:
    fl = _logic()
    ok, why = fl.arm(False, estimate_reason="waiting for a GPS 3D fix")
    assert not ok and why == "Preflight Fail: estimator: waiting for a GPS 3D fix"
    ok, why = fl.arm(False)
    assert not ok and why.startswith("Preflight Fail: estimator:")
    assert not fl.armed


def test_rtl_climbs_to_return_alt_over_here_then_returns_then_lands() -> None:
    fl = _logic(rtl_return_alt_m=6.0)
    t = _airborne_at(fl, 0.0, (8.0, -4.0, 2.0))
    fl.return_to_launch((0.0, 0.0))
    trace: list = []
    _fly(fl, t, t + 80.0, trace)
    zs = [p[2] for _, _, p in trace]
    assert max(zs) == pytest.approx(6.0, abs=1e-3)  # RTL_RETURN_ALT above home, no more
    # no horizontal move before the return altitude is reached (PX4: climb, then return)
    k_top = next(k for k, z in enumerate(zs) if z >= 6.0 - 1e-3)
    climb = [p for _, _, p in trace[:k_top]]
    assert climb and all(p[:2] == pytest.approx((8.0, -4.0), abs=1e-6) for p in climb)
    # then home at that altitude, then down: it ends landing over home
    modes = [m for _, m, _ in trace]
    assert "AUTO.LAND" in modes
    first_land = modes.index("AUTO.LAND")
    assert trace[first_land][2][:2] == pytest.approx((0.0, 0.0), abs=1e-3)
    assert trace[first_land][2][2] == pytest.approx(6.0, abs=1e-3)


def test_rtl_above_return_alt_keeps_its_altitude() -> None:
    fl = _logic(rtl_return_alt_m=3.0)
    t = _airborne_at(fl, 0.0, (5.0, 0.0, 8.0))
    fl.return_to_launch((0.0, 0.0))
    trace: list = []
    _fly(fl, t, t + 40.0, trace)
    first_land = [m for _, m, _ in trace].index("AUTO.LAND")
    assert max(p[2] for _, _, p in trace) == pytest.approx(8.0, abs=1e-3)
    assert trace[first_land][2] == pytest.approx((0.0, 0.0, 8.0), abs=1e-3)


@pytest.mark.parametrize("ground_z", [0.0, -0.19])  # the estimate of the ground at arming
def test_land_reference_stops_at_the_ground(ground_z: float) -> None:
    fl = _logic()
    t = _airborne_at(fl, ground_z, (0.0, 0.0, 2.0))
    assert fl.land()[0]
    # the vehicle sits on the ground at full thrust (touchdown never confirmed): the
    # reference descends at the land speed, then stays at the ground, still pulling down
    on_ground = VehicleState(position_m=(0.0, 0.0, ground_z))
    refs = []
    t_end = t + 30.0
    while t < t_end:
        refs.append(fl.update(t, on_ground, 7.85).reference)
        t += DT
    assert fl.armed and fl.mode == "AUTO.LAND"
    assert min(r.position_m[2] for r in refs) >= ground_z - 1e-9
    assert refs[-1].position_m[2] == pytest.approx(ground_z)
    assert refs[-1].velocity_mps[2] == pytest.approx(-fl.params.land_speed_mps)


def test_land_detection_still_disarms_on_the_ground() -> None:
    fl = _logic()
    t = _airborne_at(fl, 0.0, (0.0, 0.0, 1.0))
    assert fl.land()[0]
    state, t_end = VehicleState(position_m=(0.0, 0.0, 1.0)), t + 20.0
    while fl.armed and t < t_end:
        out = fl.update(t, state, 7.85 if state.position_m[2] > 0 else 3.0)
        # perfect velocity tracking: the land reference is a descent speed (as PX4's)
        z = max(0.0, state.position_m[2] + out.reference.velocity_mps[2] * DT)
        state = VehicleState(position_m=(0, 0, z), velocity_mps=(0, 0, 0.0 if z <= 0 else -0.5))
        t += DT
    assert not fl.armed and fl.landed_state == LANDED_ON_GROUND


@pytest.mark.parametrize("value", [0.0, 10.0, 95.0])
def test_tiltmax_outside_its_range_is_refused(value: float) -> None:
    store = ParamStore(load_params(None), load_control())
    before = store.get("MPC_TILTMAX_AIR")
    ok, why = store.set("MPC_TILTMAX_AIR", value)
    assert not ok and "MPC_TILTMAX_AIR" in why
    assert store.get("MPC_TILTMAX_AIR") == before


def test_tiltmax_in_range_is_taken_and_rtl_return_alt_exists() -> None:
    store = ParamStore(load_params(None), load_control())
    assert store.get("MPC_TILTMAX_AIR") == 90.0  # the paper's no limit, by geometry
    assert store.set("MPC_TILTMAX_AIR", 45.0)[0] and store.get("MPC_TILTMAX_AIR") == 45.0
    assert store.get("RTL_RETURN_ALT") == 10.0
    assert store.set("RTL_RETURN_ALT", 30.0)[0]
    assert not store.set("RTL_RETURN_ALT", -1.0)[0]


def test_tilt_zero_in_a_gains_file_is_a_config_error(tmp_path) -> None:
    f = tmp_path / "gains.toml"
    f.write_text("[limits]\ntilt_max_deg = 0.0\n")
    with pytest.raises(ConfigError, match="tilt_max_deg"):
        load_control(f)


def test_height_settle_says_when_home_may_be_taken() -> None:
    # PX4's "Preflight Fail: height estimate not stable" (the autopilot's estimate_ok): home is
    # the estimate at arming, so an estimate still converging is not ready. Boot: at its first
    # fix for 0.2 s (the demo armed there, home 0.2 m above the ground), then settling at
    # 0.2 m/s for 1 s, then settled: ready once a full second holds < 3 cm of it.
    hs = HeightSettle()
    t, z, ready_at = 0.0, 0.0, None
    while t < 4.0:
        hs.update(t, z)
        if t < 1.2 and (t < 0.2 or t > 0.3):  # before the drift has 3 cm, a window is not full
            assert not hs.settled, t
        if hs.settled and ready_at is None:
            ready_at = t
        if 0.2 <= t < 1.2:
            z -= 0.2 * DT
        t += DT
    assert ready_at is not None and 1.9 < ready_at < 2.2
    # at rest with the estimate's usual wander (1 cm/s: 1 cm over the window): ready after 1 s
    hs2 = HeightSettle()
    for k in range(200):
        hs2.update(k * DT, 0.01 * k * DT)
        if k * DT < 0.9 or k * DT >= 1.0:  # the window fills at 20 Hz samples
            assert hs2.settled == (k * DT >= 1.0), k
