"""Failsafes through the real processes (issue 8): ground-station link loss and geofence.

Each trigger is injected, then the PX4 behaviour observed: the announcement (STATUSTEXT), the
mode the vehicle takes, and where it ends up.
"""

from __future__ import annotations

import math
import threading
import time

import pytest

from tests.support.protocol import ARMED_FLAG, Station, takeoff, vehicle

pytestmark = pytest.mark.e2e

LOITER, LAND = (3 << 24) | (4 << 16), (6 << 24) | (4 << 16)  # quadsil.px4modes
LOW = {"flight": {"takeoff_alt_m": 1.0}}  # so that takeoff(st, 2.0) is not raised to 2.5 m
VELOCITY_ONLY = 0b1100_0000_0111 | 0b1_1100_0000  # ignore position, acceleration, yaw, rate


class Heartbeats:
    """A GCS's 1 Hz heartbeat, from a thread, until stopped (the link 'dies')."""

    def __init__(self, st: Station, hz: float = 2.0) -> None:
        self.st, self._stop = st, threading.Event()
        self.last_sent = time.monotonic()
        self._t = threading.Thread(target=self._run, args=(1.0 / hz,), daemon=True)
        self._t.start()

    def _run(self, period: float) -> None:
        while not self._stop.is_set():
            self.st.mav.heartbeat_send(6, 8, 0, 0, 4)  # MAV_TYPE_GCS
            self.last_sent = time.monotonic()
            time.sleep(period)

    def stop(self) -> None:
        self._stop.set()
        self._t.join(2)


def test_gcs_link_loss_holds_then_lands(tmp_path) -> None:
    fs = {"gcs_loss_timeout_s": 1, "gcs_loss_action": 3, "action_delay_s": 2.0}
    with vehicle(tmp_path, {"failsafe": fs, **LOW}) as v:
        st = v.st
        hb = Heartbeats(st)
        try:
            takeoff(st, 2.0)
            c = st.cursor()
        finally:
            hb.stop()
        t_lost = hb.last_sent  # the link died with the last heartbeat
        st.wait_text("GCS link lost: holding", c, 5)
        assert time.monotonic() - t_lost > 1.0  # COM_DL_LOSS_T
        st.wait("HEARTBEAT", lambda m: m.custom_mode == LOITER, 3, c)
        st.wait_text("GCS link lost: landing", c, 8)
        # COM_DL_LOSS_T (1 s) + COM_FAIL_ACT_T (2 s) of wall time before the action
        assert time.monotonic() - t_lost > 3.0
        st.wait("HEARTBEAT", lambda m: m.custom_mode == LAND, 3, c)
        st.wait("HEARTBEAT", lambda m: not m.base_mode & ARMED_FLAG, 60, c)


def test_gcs_link_loss_is_off_by_default_as_in_px4(tmp_path) -> None:
    with vehicle(tmp_path, LOW) as v:
        st = v.st
        takeoff(st, 2.0)  # one heartbeat at connection, none since
        c = st.cursor()
        time.sleep(3.0)
        assert not any("GCS link lost" in t for t in st.texts(c))
        assert st.latest("HEARTBEAT").base_mode & ARMED_FLAG


def test_geofence_breach_holds_and_returns_inside(tmp_path) -> None:
    fence = {"max_hor_dist_m": 3.0, "action": 2}
    sections = {"geofence": fence, "failsafe": {"offboard_loss_land_s": 0.0}, **LOW}
    with vehicle(tmp_path, sections) as v:
        st = v.st
        home = takeoff(st, 2.0)
        stop = threading.Event()

        def fly_north() -> None:  # a stream of 1 m/s north, straight through the fence
            while not stop.is_set():
                st.mav.set_position_target_local_ned_send(
                    0, st.target, 1, 1, VELOCITY_ONLY, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0
                )
                time.sleep(0.05)

        t = threading.Thread(target=fly_north, daemon=True)
        t.start()
        try:
            time.sleep(0.3)
            ack = st.set_mode(6)  # OFFBOARD
            assert ack.result == 0, ack
            c = st.cursor()
            st.wait_text("Geofence breached", c, 30)
            st.wait("HEARTBEAT", lambda m: m.custom_mode == LOITER, 3, c)
            c = st.cursor()  # from the breach on: before it, it also hovered inside, at home
        finally:
            stop.set()
            t.join(2)

        # It stops and comes back 1 m inside the 3 m cylinder about home, and stays.
        def inside(m) -> bool:
            r = math.hypot(m.x - home.x, m.y - home.y)
            return r < 2.2 and math.hypot(m.vx, m.vy) < 0.05

        st.wait("LOCAL_POSITION_NED", inside, 40, c)
        p = st.latest("LOCAL_POSITION_NED")
        assert p.x - home.x == pytest.approx(2.0, abs=0.25)  # back along the way it went
        assert st.latest("HEARTBEAT").base_mode & ARMED_FLAG
