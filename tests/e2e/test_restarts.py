"""Restarts (issue 8): the plant restarted under a flying autopilot, and an autopilot
restarted under a running plant."""

from __future__ import annotations

import signal

import pytest

from tests.conftest import free_udp_port
from tests.support.procs import Proc, running, wait_for
from tests.support.protocol import ARMED_FLAG, Station, takeoff, write_params

pytestmark = pytest.mark.e2e
LOW = {"flight": {"takeoff_alt_m": 1.0}}


def _plant(port: int) -> Proc:
    return Proc(["simplant", "--link", f"udpin:127.0.0.1:{port}", "--scenario", "hover"], "plant")


def _autopilot(plant_port: int, gcs_port: int, params: str) -> Proc:
    return Proc(["autopilot", "--plant", f"udpout:127.0.0.1:{plant_port}",
                 "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--gcs-bind", "127.0.0.1:0",
                 "--api", "none", "--no-zenoh", "--params", params], "autopilot")  # fmt: skip


def test_plant_restart_mid_flight_is_detected_and_fails_safe(tmp_path) -> None:
    pp, gp = free_udp_port(), free_udp_port()
    params = write_params(tmp_path, LOW)
    plant = _plant(pp)
    ap = _autopilot(pp, gp, params)
    st = Station(gp)
    second = None
    try:
        with running(plant, ap):
            st.wait_heartbeat(30)
            takeoff(st, 2.0)
            c = st.cursor()
            plant.p.send_signal(signal.SIGKILL)  # the simulator dies without a word
            plant.p.wait(5)
            second = _plant(pp)  # and comes back at t = 0, the vehicle on the ground
            st.wait_text("plant time jumped", c, 20)
            st.wait("HEARTBEAT", lambda m: not m.base_mode & ARMED_FLAG, 10, c)
            assert ap.alive(), ap.output
            # the new plant is flown as a new vehicle: it arms again once the estimate is back
            st.arm_when_ready(40)
    finally:
        st.close()
        if second is not None:
            second.stop()


def test_autopilot_restart_the_plant_holds_then_resumes(tmp_path) -> None:
    pp, gp = free_udp_port(), free_udp_port()
    params = write_params(tmp_path, LOW)
    plant = _plant(pp)
    first = _autopilot(pp, gp, params)
    st = Station(gp)
    second = None
    try:
        with running(plant):
            st.wait_heartbeat(30)
            st.arm_when_ready(40)
            first.p.send_signal(signal.SIGKILL)
            first.p.wait(5)
            second = _autopilot(pp, gp, params)  # a new process, a new source port
            c = st.cursor()
            # the new autopilot takes the plant link over and flies from the live stream
            st.wait("HEARTBEAT", lambda m: True, 20, c)
            wait_for(lambda: second.alive(), 5, "second autopilot alive")
            st.arm_when_ready(40)
            on_ground = st.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == 1, 10, c)
            assert on_ground is not None  # armed again on the ground, the plant still stepping
            assert plant.alive(), plant.output
        stats = next(x for x in plant.lines if x.startswith("simplant: stats "))
        assert '"peer_changes": 1' in stats, stats
    finally:
        st.close()
        if second is not None:
            second.stop()
