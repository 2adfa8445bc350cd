"""Flight logic and reference governor: pure, no sockets."""

from __future__ import annotations

import math

import pytest

from autopilot.flight.governor import Limits, Segment
from autopilot.flight.logic import (
    LANDED_IN_AIR,
    LANDED_ON_GROUND,
    FlightLogic,
)
from autopilot.params import FlightParams
from autopilot.trajectory.waypoints import quintic_coeffs, quintic_eval
from autopilot.types import Reference, VehicleState

LIM = Limits(2.0, 1.0, 1.0, 1.0, 0.7, 1.0)


def test_quintic_meets_boundary_conditions() -> None:
    c = quintic_coeffs(1.0, 0.5, -0.2, 4.0, 0.1, 0.3, 2.5)
    p0, v0, a0, _ = quintic_eval(c, 0.0)
    p1, v1, a1, _ = quintic_eval(c, 2.5)
    assert (p0, v0, a0) == pytest.approx((1.0, 0.5, -0.2))
    assert (p1, v1, a1) == pytest.approx((4.0, 0.1, 0.3), abs=1e-9)


@pytest.mark.parametrize(
    "start",
    [
        Reference(),
        Reference(
            position_m=(1.0, -2.0, 3.0), velocity_mps=(1.5, 0.0, -0.8), accel_mps2=(0.5, 0.2, 0.0)
        ),
    ],
)
def test_segment_stays_within_limits_and_ends_at_rest(start: Reference) -> None:
    target = (10.0, 5.0, 8.0)
    seg = Segment(start, target, math.radians(90), LIM)
    tol = 1.06  # the planner checks 24 samples with 5 % slack; densely sampled peaks stay close
    for k in range(2001):
        r = seg.sample(seg.duration_s * k / 2000)
        assert math.hypot(*r.velocity_mps[:2]) <= LIM.speed_xy_mps * tol
        assert math.hypot(*r.accel_mps2[:2]) <= LIM.accel_xy_mps2 * tol
        assert r.accel_mps2[2] <= LIM.accel_up_mps2 * tol
        assert r.velocity_mps[2] <= LIM.speed_up_mps * tol
    end = seg.sample(seg.duration_s + 1.0)
    assert end.position_m == pytest.approx(target, abs=1e-9)
    assert end.velocity_mps == pytest.approx((0, 0, 0), abs=1e-9)
    assert end.yaw_rad == pytest.approx(math.radians(90))
    # Starting from the given state: no jump.
    r0 = seg.sample(0.0)
    assert r0.position_m == pytest.approx(start.position_m)
    assert r0.velocity_mps == pytest.approx(start.velocity_mps)


def test_segment_takes_the_short_way_round_in_yaw() -> None:
    seg = Segment(Reference(yaw_rad=math.radians(170)), (0, 0, 0), math.radians(-170), LIM)
    mid = seg.sample(seg.duration_s / 2)
    assert abs(math.remainder(mid.yaw_rad - math.pi, 2 * math.pi)) < math.radians(1)


def _logic() -> FlightLogic:
    return FlightLogic(FlightParams(), hover_thrust_n=0.8 * 9.81)


def _fly(fl: FlightLogic, t0: float, t1: float, dt: float = 0.01, u1: float = 7.85) -> float:
    """Perfect tracking: the state follows the reference exactly."""
    t = t0
    state = VehicleState()
    while t < t1:
        out = fl.update(t, state, u1)
        r = out.reference
        state = VehicleState(position_m=r.position_m, velocity_mps=r.velocity_mps)
        t += dt
    return t


def test_arm_requires_a_valid_estimate_unless_forced() -> None:
    fl = _logic()
    ok, why = fl.arm(estimate_ok=False)
    assert not ok and "estimator" in why
    assert fl.arm(estimate_ok=False, force=True)[0]
    assert fl.armed


def test_takeoff_hold_land_disarm() -> None:
    fl = _logic()
    assert not fl.takeoff(2.0)[0]  # disarmed
    fl.update(0.0, VehicleState(), 0.0)
    assert fl.arm(True)[0]
    out = fl.update(0.01, VehicleState(), 0.0)
    assert not out.motors_on and out.reset_controller  # armed, idle on the ground
    assert fl.takeoff(2.0)[0]
    assert fl.mode == "AUTO.TAKEOFF"
    t = _fly(fl, 0.02, 30.0)
    assert fl.mode == "AUTO.LOITER" and fl.landed_state == LANDED_IN_AIR
    assert fl._ref.position_m[2] == pytest.approx(2.0, abs=1e-6)
    # climb never asked for more than the up-acceleration limit
    assert fl.land()[0]
    # descend with perfect velocity tracking (the land reference holds no height below the
    # vehicle: PX4's land is a velocity setpoint) until z reaches 0, then sit on the ground
    # with low thrust
    state = VehicleState(position_m=(0, 0, 2.0))
    while t < 60.0 and fl.armed:
        out = fl.update(t, state, 7.85 if state.position_m[2] > 0 else 3.0)
        z = max(0.0, state.position_m[2] + out.reference.velocity_mps[2] * 0.01)
        vz = out.reference.velocity_mps[2] if z > 0 else 0.0
        state = VehicleState(position_m=(0, 0, z), velocity_mps=(0, 0, vz))
        t += 0.01
    assert not fl.armed and fl.landed_state == LANDED_ON_GROUND
    # 2 m at 0.5 m/s is 4 s, plus the ramp, plus 1 s of detection
    assert 30.0 + 4.0 < t < 30.0 + 8.0


def test_takeoff_rejects_nonsense_altitudes() -> None:
    fl = _logic()
    fl.arm(True)
    for alt in (math.nan, math.inf, -1.0, 0.0, 1e6):
        assert not fl.takeoff(alt)[0]


def test_disarm_in_air_needs_force() -> None:
    fl = _logic()
    fl.arm(True)
    fl.takeoff(2.0)
    _fly(fl, 0.0, 20.0)
    assert not fl.disarm()[0]
    assert fl.disarm(force=True)[0]


def _landing_on_ground(fl: FlightLogic) -> float:
    """Armed in AUTO.LAND, resting on the ground (z = 0, still): the time landing began."""
    fl.update(0.0, VehicleState(), 0.0)
    assert fl.arm(True)[0] and fl.takeoff(1.0)[0]
    t = _fly(fl, 0.01, 15.0)
    assert fl.land()[0]
    return t


def test_maybe_landed_idles_the_motors_then_disarms() -> None:
    # PX4's land detector: ground contact (still + low thrust for GROUND_CONTACT_S) -> "maybe
    # landed", motors to idle at once (no pushing, no saturated moments against the ground)
    # while still armed; for the whole detection time -> landed, disarmed.
    fl = _logic()
    t0 = _landing_on_ground(fl)
    p = fl.params
    on_ground = VehicleState()
    outs, t, u1 = [], t0, 3.0  # pressing on the ground: thrust well below hover
    while fl.armed and t < t0 + 10.0:
        out = fl.update(t, on_ground, u1)
        outs.append((t, out.motors_on, fl.armed))
        u1 = 3.0 if out.motors_on else 0.0
        t += 0.01
    idle = [tt for tt, on, armed in outs if not on and armed]
    assert idle, "no maybe-landed phase"
    # idles from 0.5 s (landing starts counting): 3 N cannot hold the vehicle up, so its
    # not sinking is the ground's push (an impact, IMPACT_MARGIN_MPS2): at once, without
    # waiting GROUND_CONTACT_S
    assert idle[0] == pytest.approx(t0 + 0.5, abs=0.015)
    assert not fl.armed and fl.landed_state == LANDED_ON_GROUND
    assert t - idle[0] == pytest.approx(p.land_detect_time_s, abs=0.015)


def test_ground_contact_while_the_estimate_still_sinks() -> None:
    # After an inelastic touchdown the estimate's descent decays over ~0.3 s (the plant's IMU
    # reads rest, GPS/baro pull v to 0): low thrust with the descent slowing is contact, and the
    # motors idle before the estimate is still; low thrust with the descent speeding up (in the
    # air, at u1 < 0.8 m g) is not.
    fl = _logic()
    t0 = _landing_on_ground(fl)
    t, vz, u1 = t0, -0.5, 7.85
    t_touch = t0 + 0.6  # descending at 0.5 m/s at hover thrust until then
    idle_at = None
    while t < t0 + 1.5:  # then the estimate's descent decays at 1.5 m/s^2, thrust drops
        out = fl.update(t, VehicleState(velocity_mps=(0, 0, vz)), u1)
        if not out.motors_on and idle_at is None:
            idle_at, vz_idle = t, vz
        if t >= t_touch:
            u1 = 0.0 if not out.motors_on else 3.0
            vz = min(0.0, vz + 1.5 * 0.01)
        t += 0.01
    assert idle_at is not None and vz_idle < -0.3  # long before "still" (0.15 m/s)
    assert t_touch < idle_at < t_touch + 0.1
    fl2 = _logic()
    t0 = _landing_on_ground(fl2)
    t, vz = t0, -0.5
    while t < t0 + 1.0:  # sinking faster and faster at 2 m/s^2 with low thrust: flying
        out = fl2.update(t, VehicleState(position_m=(0, 0, 2.0), velocity_mps=(0, 0, vz)), 6.0)
        assert out.motors_on
        vz -= 2.0 * 0.01
        t += 0.01


def _descend_then(fl: FlightLogic, t0: float, accel_up_mps2: float, u1_n: float) -> float | None:
    """From t0 + 0.6 s of a 0.5 m/s descent at hover thrust, the estimate's descent changes at
    accel_up_mps2 with u1_n applied (1 ms ticks): the time the motors idle after that, or None
    within 0.3 s."""
    t, vz, dt = t0, -0.5, 0.001
    t_change = t0 + 0.6
    while t < t_change + 0.3:
        changing = t >= t_change
        out = fl.update(t, VehicleState(velocity_mps=(0, 0, vz)), u1_n if changing else 7.85)
        if not out.motors_on:
            return t - t_change
        if changing:
            vz = min(0.0, vz + accel_up_mps2 * dt)
        t += dt
    return None


def test_touchdown_impact_idles_the_motors_within_ms() -> None:
    # The plant's IMU feels the inelastic stop (-0.5 m/s within 50 ms: +10 m/s^2) at hover
    # thrust: the thrust cannot give that, the ground does; the motors idle before the velocity
    # loop has cut the thrust (which tilts the thrust vector's command into the moment limits).
    fl = _logic()
    after = _descend_then(fl, _landing_on_ground(fl), 10.0, 7.85)
    assert after is not None and after < 0.015
    # In the air: braking at +1.4 m/s^2 with the thrust that gives it (9 N on 0.8 kg) plus a
    # gust of +0.5 m/s^2 is flight, not contact.
    fl2 = _logic()
    assert _descend_then(fl2, _landing_on_ground(fl2), 1.4 + 0.5, 9.0) is None


def test_maybe_landed_false_alarm_resumes_control() -> None:
    # Idling in the air (a false alarm): the vehicle sinks, is no longer still, and the motors
    # come back on with the controller reset; no disarm.
    fl = _logic()
    t0 = _landing_on_ground(fl)
    t = t0
    while t < t0 + 1.2:
        out = fl.update(t, VehicleState(position_m=(0, 0, 0.3)), 3.0 if t < t0 + 1.0 else 0.0)
        t += 0.01
    assert not out.motors_on and fl.armed
    out = fl.update(t, VehicleState(position_m=(0, 0, 0.29), velocity_mps=(0, 0, -0.5)), 0.0)
    assert out.motors_on and out.reset_controller and fl.armed
    assert fl.mode == "AUTO.LAND"


def test_takeoff_in_the_air_never_descends() -> None:
    # PX4's navigator: a takeoff below the current altitude holds the current one, and says so.
    fl = _logic()
    fl.update(0.0, VehicleState(), 0.0)
    assert fl.arm(True)[0] and fl.takeoff(3.0)[0]
    t = _fly(fl, 0.01, 20.0)
    assert fl.update(t, VehicleState(position_m=(0, 0, 3.0)), 7.85).reference.position_m[2] == (
        pytest.approx(3.0, abs=1e-6)
    )
    assert fl.takeoff(1.0)[0]
    assert any("Already higher" in e.text for e in fl.events)
    _fly(fl, t, t + 10.0)
    assert fl._ref.position_m[2] == pytest.approx(3.0, abs=1e-6)


def test_controller_held_reset_until_the_takeoff_leaves_the_ground() -> None:
    # PX4 resets its rate integrators while landed: the ground pins the vehicle while the
    # thrust builds, and a controller left running winds its moments up against it (8 N m
    # for 0.3 s in gs demo). Reset every tick while within TAKEOFF_CLEAR_M of home and still.
    fl = _logic()
    fl.update(0.0, VehicleState(), 0.0)
    assert fl.arm(True)[0] and fl.takeoff(2.0)[0]
    outs = [fl.update(0.01 * k, VehicleState(), 7.0) for k in range(1, 50)]
    assert all(o.motors_on and o.reset_controller for o in outs)
    up = VehicleState(position_m=(0, 0, 0.1), velocity_mps=(0, 0, 0.3))
    assert not fl.update(0.5, up, 8.5).reset_controller
