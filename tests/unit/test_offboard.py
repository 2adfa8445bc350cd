"""Offboard setpoints: every PX4 multicopter type_mask, the frames, refusals, the follower."""

from __future__ import annotations

import math

import pytest

from autopilot.flight.governor import Limits
from autopilot.flight.offboard import (
    ACC,
    FORCE_SET,
    POS,
    VEL,
    YAW_IGNORE,
    YAW_RATE_IGNORE,
    OffboardFollower,
    OffboardSetpoint,
    decode,
)
from autopilot.types import Reference

HERE = (1.0, 2.0, 3.0)  # vehicle, ENU
YAW = math.pi / 2  # internal yaw pi/2 = facing north = NED yaw 0
NED_P, NED_V, NED_A = (10.0, 20.0, -5.0), (1.0, -1.0, 0.5), (0.1, 0.2, -0.3)

# PX4's accepted multicopter combinations (group bits ignored), with and without yaw/yaw rate.
COMBOS = {
    "position": VEL | ACC,
    "velocity": POS | ACC,
    "acceleration": POS | VEL,
    "position+velocity": ACC,
    "position+velocity+acceleration": 0,
}


@pytest.mark.parametrize("name", COMBOS)
@pytest.mark.parametrize(
    "yaw_bits",
    [YAW_IGNORE | YAW_RATE_IGNORE, YAW_RATE_IGNORE, YAW_IGNORE],
    ids=["none", "yaw", "rate"],
)
def test_every_combination_decodes_in_local_ned(name: str, yaw_bits: int) -> None:
    sp = decode(COMBOS[name] | yaw_bits, 1, NED_P, NED_V, NED_A, 0.3, 0.2, HERE, YAW)
    assert isinstance(sp, OffboardSetpoint), sp
    assert (sp.position_m is not None) == ("position" in name)
    assert (sp.velocity_mps is not None) == ("velocity" in name)
    assert (sp.accel_mps2 is not None) == ("acceleration" in name)
    if sp.position_m is not None:
        assert sp.position_m == pytest.approx((20.0, 10.0, 5.0))  # NED -> ENU
    if sp.velocity_mps is not None:
        assert sp.velocity_mps == pytest.approx((-1.0, 1.0, -0.5))
    if sp.accel_mps2 is not None:
        assert sp.accel_mps2 == pytest.approx((0.2, 0.1, 0.3))
    assert (sp.yaw_rad is not None) == (not yaw_bits & YAW_IGNORE)
    if sp.yaw_rad is not None:
        assert sp.yaw_rad == pytest.approx(math.pi / 2 - 0.3)
    if sp.yaw_rate_radps is not None:
        assert sp.yaw_rate_radps == pytest.approx(-0.2)  # about down -> about up


def test_body_ned_is_relative_and_heading_aligned() -> None:
    # Vehicle facing east (internal yaw 0 = NED yaw pi/2): body x forward = east.
    sp = decode(VEL | ACC | YAW_IGNORE | YAW_RATE_IGNORE, 8, (2.0, 1.0, -1.0), NED_V, NED_A,
                0, 0, HERE, 0.0)  # fmt: skip
    assert isinstance(sp, OffboardSetpoint)
    # 2 m forward (east), 1 m right (south), 1 m up, from the vehicle
    assert sp.position_m == pytest.approx((HERE[0] + 2.0, HERE[1] - 1.0, HERE[2] + 1.0))
    sp = decode(POS | ACC | YAW_IGNORE | YAW_RATE_IGNORE, 8, NED_P, (1.0, 0.0, 0.0), NED_A,
                0, 0, HERE, 0.0)  # fmt: skip
    assert sp.velocity_mps == pytest.approx((1.0, 0.0, 0.0))  # forward = east


def test_local_offset_is_relative_to_the_vehicle() -> None:
    sp = decode(VEL | ACC | YAW_IGNORE | YAW_RATE_IGNORE, 7, (1.0, 0.0, 0.0), NED_V, NED_A,
                0, 0, HERE, YAW)  # fmt: skip
    assert sp.position_m == pytest.approx((HERE[0], HERE[1] + 1.0, HERE[2]))  # 1 m north


@pytest.mark.parametrize(
    ("mask", "frame", "pos", "why"),
    [
        (FORCE_SET | VEL | ACC, 1, NED_P, "force"),
        (1 | VEL | ACC, 1, NED_P, "partially"),  # x ignored, y/z not
        (POS | VEL | ACC, 1, NED_P, "no position"),
        (VEL | ACC, 1, (math.nan, 0.0, 0.0), "non-finite"),
        (VEL | ACC, 1, (1e6, 0.0, 0.0), "beyond"),
        (VEL | ACC, 3, NED_P, "frame"),  # MAV_FRAME_GLOBAL_RELATIVE_ALT
    ],
)
def test_refusals_say_why(mask: int, frame: int, pos, why: str) -> None:
    r = decode(mask | YAW_IGNORE | YAW_RATE_IGNORE, frame, pos, NED_V, NED_A, 0, 0, HERE, YAW)
    assert isinstance(r, str) and why in r


def test_nonfinite_yaw_is_refused_only_when_used() -> None:
    assert isinstance(decode(VEL | ACC | YAW_RATE_IGNORE, 1, NED_P, NED_V, NED_A, math.nan, 0,
                             HERE, YAW), str)  # fmt: skip
    ok = decode(VEL | ACC | YAW_IGNORE | YAW_RATE_IGNORE, 1, NED_P, NED_V, NED_A, math.nan,
                math.nan, HERE, YAW)  # fmt: skip
    assert isinstance(ok, OffboardSetpoint)


LIM = Limits(2.0, 1.0, 1.0, 1.0, 0.7, 1.0)


def test_follower_reaches_a_position_target_within_limits() -> None:
    f = OffboardFollower(Reference(position_m=(0, 0, 2)), LIM)
    sp = OffboardSetpoint(position_m=(4.0, 0.0, 3.0))
    t, r = 0.0, None
    while t < 30.0:
        r = f.update(t, sp)
        assert math.hypot(*r.accel_mps2[:2]) <= LIM.accel_xy_mps2 * 1.06
        assert r.accel_mps2[2] <= LIM.accel_up_mps2 * 1.06
        t += 0.01
    assert r.position_m == pytest.approx((4.0, 0.0, 3.0), abs=1e-6)


def test_follower_slews_velocity_at_the_acceleration_limit() -> None:
    f = OffboardFollower(Reference(position_m=(0, 0, 2)), LIM)
    sp = OffboardSetpoint(velocity_mps=(1.0, 0.0, 0.0))
    r = f.update(0.0, sp)
    for k in range(1, 51):
        r = f.update(k * 0.01, sp)
    assert r.velocity_mps[0] == pytest.approx(0.5, abs=0.02)  # 0.5 s at 1 m/s^2
    for k in range(51, 301):
        r = f.update(k * 0.01, sp)
    assert r.velocity_mps[0] == pytest.approx(1.0)
    assert r.position_m[0] == pytest.approx(0.5 * 1.0 * 1.0**2 + 1.0 * 2.0, abs=0.03)


def test_follower_passes_a_near_feedforward_stream_through() -> None:
    f = OffboardFollower(Reference(position_m=(0, 0, 2)), LIM)
    sp = OffboardSetpoint(position_m=(0.1, 0, 2), velocity_mps=(0.5, 0, 0), accel_mps2=(0, 0, 0))
    r = f.update(0.0, sp)
    assert r.position_m == (0.1, 0, 2) and r.velocity_mps == (0.5, 0, 0)
