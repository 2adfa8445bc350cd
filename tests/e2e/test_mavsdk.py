"""MAVSDK (pip `mavsdk` 4.x, the C++ library in-process), written by others, flies the real
processes in lockstep: connect on the API link (udpin, like 14540 but a free port), wait until
healthy and armable, arm, take off, offboard position setpoints to two points, land, disarm.

Each step is checked on the vehicle by a second, independent client (our recording ground
station on the GCS link, LOCAL_POSITION_NED/HEARTBEAT), not only by MAVSDK's return values.
"""

from __future__ import annotations

import contextlib
import math
import time

import pytest

from quadsil import px4modes
from tests.conftest import free_udp_port
from tests.support.procs import wait_for
from tests.support.protocol import ARMED_FLAG, LANDING, ON_GROUND, Station, vehicle

mavsdk = pytest.importorskip("mavsdk", minversion="4.0")
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.offboard import Offboard, PositionNedYaw  # noqa: E402
from mavsdk.plugins.telemetry import Telemetry  # noqa: E402

pytestmark = pytest.mark.e2e

MODE = {name: m.custom_mode for name, m in px4modes.MODES.items()}


@contextlib.contextmanager
def mavsdk_system(port: int):
    cfg = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    m = mavsdk.Mavsdk(cfg)
    try:
        assert m.add_any_connection(f"udpin://127.0.0.1:{port}") == mavsdk.ConnectionResult.SUCCESS
        system = m.first_autopilot(30.0)
        assert system is not None, "MAVSDK found no autopilot"
        yield system
    finally:
        m.destroy()
        cfg.destroy()


def _wait_armable(tel: Telemetry, timeout: float = 40.0):
    def ok():
        h = tel.health()
        return h.is_armable and h.is_local_position_ok and h.is_global_position_ok and h

    return wait_for(ok, timeout, "MAVSDK health: armable with a position", poll=0.2)


def test_mavsdk_arm_takeoff_offboard_two_points_land_disarm(tmp_path) -> None:
    api_port = free_udp_port()
    with vehicle(tmp_path, api_port=api_port) as v, mavsdk_system(api_port) as system:
        st: Station = v.st
        assert system.autopilot_type() == mavsdk.Autopilot.PX4
        assert system.vehicle_type() == mavsdk.Vehicle.MULTICOPTER
        tel, action, offboard = Telemetry(system), Action(system), Offboard(system)
        h = _wait_armable(tel)
        assert h.is_gyrometer_calibration_ok and h.is_accelerometer_calibration_ok
        assert h.is_magnetometer_calibration_ok

        # MIS_TAKEOFF_ALT through MAVSDK's own parameter use (PX4's name), read back by us.
        action.set_takeoff_altitude(2.0)
        assert st.param_read("MIS_TAKEOFF_ALT").param_value == pytest.approx(2.0)
        assert action.get_takeoff_altitude() == pytest.approx(2.0)

        action.arm()
        st.wait("HEARTBEAT", lambda m: m.base_mode & ARMED_FLAG, 5)
        wait_for(tel.armed, 5, "MAVSDK sees armed")
        st.command_long(512, 242)  # REQUEST_MESSAGE HOME_POSITION (to us)
        home = st.latest("HOME_POSITION")

        action.takeoff()
        z = home.z - 2.0
        st.wait("POSITION_TARGET_LOCAL_NED", lambda m: abs(m.z - z) < 1e-3 and abs(m.vz) < 1e-3, 40)
        st.wait("LOCAL_POSITION_NED", lambda m: abs(m.z - z) < 0.1, 20)
        wait_for(tel.in_air, 5, "MAVSDK sees in air")

        # Offboard: PX4 needs a setpoint before start(); MAVSDK then streams it itself.
        here = st.latest("LOCAL_POSITION_NED")
        offboard.set_position_ned(PositionNedYaw(here.x, here.y, here.z, 0.0))
        offboard.start()
        st.wait("HEARTBEAT", lambda m: m.custom_mode == MODE["OFFBOARD"], 5)
        for n, e, d in ((home.x + 2.0, home.y + 1.0, home.z - 2.5),
                        (home.x - 1.0, home.y - 1.0, home.z - 1.5)):  # fmt: skip
            offboard.set_position_ned(PositionNedYaw(n, e, d, 0.0))

            def at(m, p=(n, e, d)):
                return math.dist((m.x, m.y, m.z), p) < 0.15 and math.hypot(m.vx, m.vy) < 0.1

            st.wait("LOCAL_POSITION_NED", at, 40)
        # yaw_deg 0 (north) was flown too
        assert abs(st.latest("ATTITUDE").yaw) < 0.05

        c = st.cursor()
        action.land()
        st.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == LANDING, 5, c)
        st.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == ON_GROUND, 60, c)
        with contextlib.suppress(mavsdk.MavsdkError):
            action.disarm()  # PX4 has usually disarmed itself on touchdown already
        st.wait("HEARTBEAT", lambda m: not m.base_mode & ARMED_FLAG, 10, c)
        wait_for(lambda: not tel.armed(), 5, "MAVSDK sees disarmed")
        assert v.ap.alive(), v.output()


def test_mavsdk_health_all_ok_before_arming(tmp_path) -> None:
    api_port = free_udp_port()
    with vehicle(tmp_path, api_port=api_port), mavsdk_system(api_port) as system:
        tel = Telemetry(system)
        _wait_armable(tel)
        time.sleep(3.0)  # HOME_POSITION is a 0.5 Hz stream: two periods
        assert tel.health().is_home_position_ok
