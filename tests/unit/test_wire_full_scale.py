"""Normalised thrust on the wire is relative to the configured full scale on both sides; a
full-scale announcement that disagrees with the vehicle is refused with a clear message."""

from __future__ import annotations

import pytest

from autopilot.mavlink.plant_codec import actuator_fields, full_scale_announcement
from quadsil import wire


def test_raised_limit_round_trips_through_the_wire():
    u = (10.8, 0.5, -1.0, 2.0)
    controls, mode, _ = actuator_fields(u, True, True, thrust_full_n=10.8, moment_full=8.0)
    assert controls[0] == pytest.approx(1.0) and mode & wire.MAV_MODE_FLAG_SAFETY_ARMED
    back, bad = wire.inputs_from_controls(controls, 10.8, 8.0)
    assert back == pytest.approx(u) and bad == 0
    # the same controls read with the paper's 9 N scale would be 9 N: why a mismatch matters
    assert wire.inputs_from_controls(controls)[0][0] == pytest.approx(9.0)


def test_full_scale_check():
    ann = dict(full_scale_announcement(10.8, 8.0))
    assert ann == {b"THR_FULL_N": 10.8, b"MOM_FULL": 8.0}
    assert wire.full_scale_mismatch(wire.FULL_THRUST_NAME, 10.8, 10.8) is None
    # float32 on the wire: 10.8 arrives as 10.800000190734863
    assert wire.full_scale_mismatch(wire.FULL_THRUST_NAME, 10.800000190734863, 10.8) is None
    msg = wire.full_scale_mismatch(wire.FULL_THRUST_NAME, 9.0, 10.8)
    assert msg and "thrust mismatch" in msg and "9 N" in msg and "10.8 N" in msg
    assert "QS_U1_MAX" in msg
    assert wire.full_scale_mismatch(wire.FULL_MOMENT_NAME, float("nan"), 8.0)
    assert wire.full_scale_mismatch("OTHER", 1.0, 2.0) is None
