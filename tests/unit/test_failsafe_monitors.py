"""Each failsafe monitor (autopilot.failsafes) on its own, without a process: trigger, timeout,
action, recovery. Times are plain numbers (the monitors take `now`)."""

from __future__ import annotations

from dataclasses import replace

import pytest

from autopilot import failsafes as fs
from autopilot.params import FailsafeParams, GeofenceParams

P = FailsafeParams()


# --- GCS data link --------------------------------------------------------------------------
def test_gcs_link_off_by_default_and_before_any_gcs():
    m = fs.GcsLinkMonitor()
    assert m.update(100.0, 0.0, True, P) is None  # NAV_DLL_ACT 0: disabled (PX4's default)
    on = replace(P, gcs_loss_action=fs.DLL_LAND)
    assert m.update(100.0, None, True, on) is None  # never heard a ground station


@pytest.mark.parametrize(
    ("act", "kind"), [(fs.DLL_HOLD, None), (fs.DLL_RETURN, fs.RETURN), (fs.DLL_LAND, fs.LAND)]
)
def test_gcs_link_hold_then_action_then_regained(act, kind):
    p = replace(P, gcs_loss_action=act, gcs_loss_timeout_s=10, action_delay_s=5.0)
    m = fs.GcsLinkMonitor()
    assert m.update(10.0, 0.0, True, p) is None  # exactly the timeout: not yet
    a = m.update(10.01, 0.0, True, p)
    assert a is not None and a.kind == fs.HOLD and "GCS link lost" in a.text
    assert m.active == "gcs link lost"
    assert m.update(15.0, 0.0, True, p) is None  # COM_FAIL_ACT_T not over
    a = m.update(15.02, 0.0, True, p)
    if kind is None:
        assert a is None  # NAV_DLL_ACT 1: the hold is the action
    else:
        assert a is not None and a.kind == kind
        assert m.active == "gcs link lost: acting"
        assert m.update(30.0, 0.0, True, p) is None  # acts once
    a = m.update(31.0, 30.5, True, p)  # a heartbeat again
    assert a is not None and a.kind is None and a.text == "GCS link regained"
    assert m.active is None
    assert m.update(32.0, 31.5, True, p) is None


def test_gcs_link_lost_on_the_ground_does_nothing_later():
    p = replace(P, gcs_loss_action=fs.DLL_LAND)
    m = fs.GcsLinkMonitor()
    assert m.update(11.0, 0.0, False, p) is None
    assert m.update(30.0, 0.0, True, p) is None  # took off meanwhile: no surprise landing
    assert m.active is None


# --- offboard stream ------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("act", "kind"),
    [(fs.OBL_POSITION, fs.HOLD), (fs.OBL_HOLD, fs.HOLD), (fs.OBL_RETURN, fs.RETURN),
     (fs.OBL_LAND, fs.LAND)],
)  # fmt: skip
def test_offboard_loss_honours_com_obl_rc_act(act, kind):
    p = replace(P, offboard_loss_action=act, offboard_loss_timeout_s=1.0)
    m = fs.OffboardLossMonitor()
    assert m.update(1.0, 0.0, "OFFBOARD", True, p) is None  # exactly COM_OF_LOSS_T
    a = m.update(1.01, 0.0, "OFFBOARD", True, p)
    assert a is not None and a.kind == kind and "Offboard stream lost" in a.text


def test_offboard_loss_not_armed_not_offboard_or_never_streamed():
    m = fs.OffboardLossMonitor()
    assert m.update(50.0, 0.0, "OFFBOARD", False, P) is None
    assert m.update(50.0, 0.0, "AUTO.LOITER", True, P) is None
    assert m.update(50.0, None, "OFFBOARD", True, P) is None


def test_offboard_hold_lands_after_qs_obl_land_t_unless_someone_chose_a_mode():
    p = replace(P, offboard_loss_land_s=10.0)
    m = fs.OffboardLossMonitor()
    assert m.update(2.0, 0.0, "OFFBOARD", True, p).kind == fs.HOLD
    assert m.update(12.0, 0.0, "AUTO.LOITER", True, p) is None  # 10 s: not over
    a = m.update(12.01, 0.0, "AUTO.LOITER", True, p)
    assert a is not None and a.kind == fs.LAND and "still lost" in a.text
    assert m.update(30.0, 0.0, "AUTO.LOITER", True, p) is None  # once
    # Recovery: the operator took over (another mode) before the landing: the monitor lets go.
    m = fs.OffboardLossMonitor()
    m.update(2.0, 0.0, "OFFBOARD", True, p)
    assert m.update(3.0, 0.0, "AUTO.MISSION", True, p) is None
    assert m.update(20.0, 0.0, "AUTO.LOITER", True, p) is None
    # QS_OBL_LAND_T = 0: hold for ever.
    m = fs.OffboardLossMonitor()
    never = replace(p, offboard_loss_land_s=0.0)
    m.update(2.0, 0.0, "OFFBOARD", True, never)
    assert m.update(1e6, 0.0, "AUTO.LOITER", True, never) is None


def test_offboard_return_or_land_does_not_land_again_later():
    p = replace(P, offboard_loss_action=fs.OBL_RETURN)
    m = fs.OffboardLossMonitor()
    assert m.update(2.0, 0.0, "OFFBOARD", True, p).kind == fs.RETURN
    assert m.update(100.0, 0.0, "AUTO.RTL", True, p) is None


# --- geofence -------------------------------------------------------------------------------
GF = GeofenceParams(action=fs.GF_HOLD, max_hor_dist_m=10.0, max_ver_dist_m=5.0)
HOME = (1.0, 2.0, 0.5)


def test_inside_fence_and_clamp():
    assert fs.inside_fence((1.0 + 9.9, 2.0, 3.0), HOME, GF)
    assert not fs.inside_fence((1.0 + 10.1, 2.0, 3.0), HOME, GF)
    assert not fs.inside_fence((1.0, 2.0, 5.6), HOME, GF)
    assert fs.inside_fence((1e4, 0.0, 1e4), HOME, replace(GF, max_hor_dist_m=0, max_ver_dist_m=0))
    c = fs.fence_clamp((1.0 + 20.0, 2.0, 10.0), HOME, GF)
    assert c == pytest.approx((1.0 + 9.0, 2.0, 0.5 + 4.0))


@pytest.mark.parametrize(
    ("action", "kind"),
    [(fs.GF_WARN, fs.WARN), (fs.GF_HOLD, fs.GOTO), (fs.GF_RETURN, fs.RETURN),
     (fs.GF_LAND, fs.LAND)],
)  # fmt: skip
def test_geofence_breach_acts_once_and_ends_inside(action, kind):
    gf = replace(GF, action=action)
    m = fs.GeofenceMonitor()
    assert m.update((5.0, 2.0, 2.0), HOME, True, gf) is None
    out = (1.0 + 12.0, 2.0, 2.0)
    a = m.update(out, HOME, True, gf)
    assert a is not None and a.kind == kind and a.text == "Geofence breached"
    if kind == fs.GOTO:
        assert fs.inside_fence(a.target_m, HOME, gf)
    assert m.active == "geofence breach"
    assert m.update(out, HOME, True, gf) is None  # once per breach
    assert m.update((5.0, 2.0, 2.0), HOME, True, gf) is None
    assert m.active is None
    assert m.update(out, HOME, True, gf).kind == kind  # a new breach acts again


def test_geofence_off_or_on_the_ground():
    m = fs.GeofenceMonitor()
    far = (1e3, 0.0, 2.0)
    assert m.update(far, HOME, True, replace(GF, action=fs.GF_NONE)) is None
    assert m.update(far, HOME, False, GF) is None and m.active is None


# --- sensor stream --------------------------------------------------------------------------
def test_sensor_silence_real_time_lands_after_the_timeout():
    m = fs.SensorSilenceMonitor()
    assert m.update(10.2, 10.0, True, False, 0.2) is None
    a = m.update(10.21, 10.0, True, False, 0.2)
    assert a is not None and a.kind == fs.FAILSAFE_LAND and a.reason == "sensor stream lost"
    assert m.update(10.3, 10.0, False, False, 0.2) is None  # disarmed: nothing to do
    assert m.update(10.3, None, True, False, 0.2) is None  # never heard: not a loss


def test_sensor_silence_lockstep_only_says_it_once_per_silence():
    m = fs.SensorSilenceMonitor()
    assert m.update(10.9, 10.0, True, True, 0.2) is None  # lockstep: at least 1 s
    a = m.update(11.01, 10.0, True, True, 0.2)
    assert a is not None and a.kind is None and "simulation paused" in a.text
    assert m.update(20.0, 10.0, True, True, 0.2) is None
    assert m.update(20.1, 20.05, True, True, 0.2) is None  # the plant is back
    assert m.update(21.2, 20.05, True, True, 0.2).text == a.text  # a new silence is told


# --- estimator health and applying an action ------------------------------------------------
def test_estimator_invalid_while_armed_lands():
    assert fs.estimator_action(True, "", True) is None
    assert fs.estimator_action(False, "gps timeout", False) is None
    a = fs.estimator_action(False, "gps timeout", True)
    assert a.kind == fs.FAILSAFE_LAND and a.reason == "estimator: gps timeout"


class FakeFlight:
    def __init__(self, flying: bool = True) -> None:
        self.flying, self.calls = flying, []

    def hold(self):
        self.calls.append("hold")
        return True, ""

    def land(self):
        self.calls.append("land")
        return (True, "") if self.flying else (False, "Land denied: not flying")

    def return_to_launch(self, home_xy=(0.0, 0.0)):
        self.calls.append(("rtl", home_xy))

    def goto(self, target_m, yaw_rad):
        self.calls.append(("goto", target_m))
        return True, ""

    def failsafe_land(self, reason):
        self.calls.append(("failsafe_land", reason))


def test_apply_drives_the_flight_logic():
    f = FakeFlight()
    assert fs.apply(fs.Action(fs.RETURN), f, (1.0, 2.0))
    assert fs.apply(fs.Action(fs.GOTO, target_m=(1.0, 1.0, 1.0)), f, (0.0, 0.0))
    assert fs.apply(fs.Action(fs.FAILSAFE_LAND, reason="x"), f, (0.0, 0.0))
    assert fs.apply(fs.Action(None, "just say it"), f, (0.0, 0.0))
    assert f.calls == [("rtl", (1.0, 2.0)), ("goto", (1.0, 1.0, 1.0)), ("failsafe_land", "x")]
    grounded = FakeFlight(flying=False)
    assert not fs.apply(fs.Action(fs.LAND), grounded, (0.0, 0.0))
    assert grounded.calls == ["land", "hold"]  # refused: the lost mode is left all the same
