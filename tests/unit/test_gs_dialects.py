"""gs dialects (PX4 / ArduPilot by HEARTBEAT.autopilot) and the trajectories gs streams.

The streamed shapes must be the onboard library's (same defaults, same parameters): checked
against autopilot/trajectory at many times, so the two cannot drift apart unnoticed.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from autopilot.command_checks import trajectory_request
from autopilot.trajectory import make_trajectory
from groundstation import dialects, trajstream
from groundstation.dialects import ARDUPILOT, PX4, UnknownDialect, Unsupported
from quadsil.frames import enu_to_ned


def hb(autopilot: int, custom_mode: int):
    return SimpleNamespace(autopilot=autopilot, custom_mode=custom_mode, base_mode=0)


def test_dialect_from_heartbeat_autopilot() -> None:
    assert dialects.for_autopilot(12) is PX4
    assert dialects.for_autopilot(3) is ARDUPILOT
    with pytest.raises(UnknownDialect) as e:
        dialects.for_autopilot(4)
    assert e.value.code == 2
    assert "MAV_AUTOPILOT_OPENPILOT" in str(e.value) and "ArduPilot" in str(e.value)


def test_mode_names_in_each_dialect() -> None:
    assert dialects.mode_name(hb(12, (3 << 24) | (4 << 16))) == "AUTO.LOITER"
    assert dialects.mode_name(hb(3, 4)) == "GUIDED"
    assert dialects.mode_name(hb(3, 9)) == "LAND"
    assert dialects.mode_name(hb(3, 99)) == "custom 0x00000063"
    assert dialects.mode_name(hb(4, 7)) == "custom 0x00000007"


@pytest.mark.parametrize(
    ("typed", "px4", "ardu"),
    [
        ("hold", ("AUTO.LOITER", [1, 4, 3]), ("GUIDED", [1, 4, 0])),
        ("land", ("AUTO.LAND", [1, 4, 6]), ("LAND", [1, 9, 0])),
        ("rtl", ("AUTO.RTL", [1, 4, 5]), ("RTL", [1, 6, 0])),
        ("mission", ("AUTO.MISSION", [1, 4, 4]), ("AUTO", [1, 3, 0])),
        ("offboard", ("OFFBOARD", [1, 6, 0]), ("GUIDED", [1, 4, 0])),
        ("AUTO.LOITER", ("AUTO.LOITER", [1, 4, 3]), ("GUIDED", [1, 4, 0])),
    ],
)
def test_the_same_words_in_both_dialects(typed, px4, ardu) -> None:
    assert PX4.lookup_mode(typed) == px4
    assert ARDUPILOT.lookup_mode(typed) == ardu


def test_modes_a_vehicle_does_not_have_are_unsupported_with_a_reason() -> None:
    with pytest.raises(Unsupported, match="streams it as GUIDED") as e:
        ARDUPILOT.lookup_mode("trajectory")
    assert e.value.code == 2
    with pytest.raises(Unsupported, match="known: STABILIZE"):
        ARDUPILOT.lookup_mode("warp")
    with pytest.raises(Unsupported, match="PX4: unknown mode 'GUIDED'"):
        PX4.lookup_mode("GUIDED")
    assert ARDUPILOT.lookup_mode("loiter") == ("LOITER", [1, 5, 0])
    with pytest.raises(Unsupported, match="formation"):
        dialects.require(ARDUPILOT, "formation")
    dialects.require(PX4, "formation")


@pytest.mark.parametrize("name", ["circle", "helix", "figure8", "paper", "hover"])
@pytest.mark.parametrize(("size", "rate"), [(None, None), (2.0, 0.7)])
def test_streamed_shapes_are_the_onboard_library(name, size, rate) -> None:
    """gs's closed forms = the autopilot's, for the same MAV_CMD_USER_1 parameters."""
    ids = {"paper": 0, "circle": 1, "helix": 2, "figure8": 3, "hover": 4}
    p = [ids[name], math.nan if size is None else size, math.nan if rate is None else rate]
    lib_name, kw = trajectory_request([*p, math.nan])
    onboard = make_trajectory(lib_name, **kw)
    mine = trajstream.shape(name, size, rate)
    d = trajstream.DEFAULTS[name]["duration"]
    assert d == pytest.approx(onboard.duration_s)
    for k in range(40):
        t = 0.37 * k
        a, b = onboard.sample(t), mine(t)
        assert b.p == pytest.approx(a.position_m, abs=1e-9)
        assert b.v == pytest.approx(a.velocity_mps, abs=1e-9)
        assert b.a == pytest.approx(a.accel_mps2, abs=1e-9)


def test_plan_leads_in_from_the_vehicle_and_ends_at_rest() -> None:
    f = trajstream.shape("circle", 2.0, 0.5)
    origin = (1.0, 2.0, -3.0)
    start = (0.5, 1.5, -3.0)
    plan = trajstream.Plan.make(f, 10.0, origin, start)
    assert plan.lead_s >= trajstream.LEAD_S
    p, v, _ = plan.at(0.0)
    assert p == pytest.approx(start) and v == pytest.approx((0, 0, 0))
    shape0 = tuple(o + e for o, e in zip(origin, enu_to_ned(f(0.0).p), strict=True))
    p, v, _ = plan.at(plan.lead_s)
    assert p == pytest.approx(shape0)
    assert plan.progress(plan.lead_s) == 0.0 and plan.progress(plan.total_s) == 1.0
    # lead-in: min-jerk, peak speed within LEAD_SPEED_MPS
    peak = max(math.hypot(*plan.at(plan.lead_s * k / 50)[1]) for k in range(51))
    assert peak <= trajstream.LEAD_SPEED_MPS + 1e-9
    p_end, v_end, a_end = plan.at(plan.total_s + 5.0)
    assert p_end == pytest.approx(plan.at(plan.total_s - 1e-9)[0], abs=1e-6)
    assert v_end == (0.0, 0.0, 0.0) and a_end == (0.0, 0.0, 0.0)


def test_a_long_lead_in_is_slow() -> None:
    plan = trajstream.Plan.make(trajstream.shape("hover", None, None), 5.0, (10, 0, -3), (0, 0, -3))
    assert plan.lead_s == pytest.approx(1.875 * 10 / trajstream.LEAD_SPEED_MPS)


def test_a_streamed_trajectory_stops_when_the_vehicle_goes_silent(monkeypatch) -> None:
    """No hang: a vehicle that stops talking mid-stream ends the command (NoVehicle)."""
    import time as _time

    from groundstation import commands
    from groundstation.link import NoVehicle

    class Link:
        def __init__(self) -> None:
            self.timeout_s = 0.1
            self.listeners: list = []
            self.last_wall = {"HEARTBEAT": _time.monotonic()}
            self.streamer = None
            self.last_tracking = None
            self.last = {"HEARTBEAT": hb(12, 0)}

        def add_periodic(self, period_s, fn):
            return [period_s, fn, 0.0]

        def remove_periodic(self, job):
            pass

        def recv(self, types, timeout_s):
            _time.sleep(0.01)
            return None

    lk = Link()
    plan = trajstream.Plan.make(trajstream.shape("hover", None, None), 5.0, (0, 0, -3), (0, 0, -3))
    lk.streamer = trajstream.Streamer(lk, plan, None)
    lk.streamer.start_clock()
    monkeypatch.setattr(commands, "STREAM_SILENCE_S", 0.2)
    t0 = _time.monotonic()
    with pytest.raises(NoVehicle, match="silent"):
        commands.follow_stream(lk, 30.0)
    assert _time.monotonic() - t0 < 5.0 and lk.streamer is None


def test_a_mode_no_dialect_has_is_a_usage_error_before_any_link() -> None:
    with pytest.raises(dialects.UsageError, match="unknown mode 'nonsense'") as e:
        dialects.check_mode_name("nonsense")
    assert e.value.code == 2
    dialects.check_mode_name("GUIDED")  # ArduPilot's
    dialects.check_mode_name("AUTO.TRAJECTORY")  # quadsil's
