"""What MAVSDK users meet on quadsil: the Telemetry subscriptions that PX4 feeds (odometry,
imu, altitude, actuator output status, unix epoch time, scaled pressure, ground truth,
battery) deliver sane values, and a mission with speeds (MAVSDK's mission plugin sends a
DO_CHANGE_SPEED after each waypoint that has one) uploads and flies to the end.

The stack is `gs sitl`'s (simplant + autopilot, lockstep); MAVSDK 4.x in-process on the API
link. The values are checked against the vehicle's own position messages (home: the
peers' default, 47.397742 N 8.545594 E, 488 m).
"""

from __future__ import annotations

import math
import threading

import pytest

from tests.conftest import free_udp_port
from tests.e2e.test_differential import quadsil_stack
from tests.support.mavsdk_home import known_home
from tests.support.procs import wait_for

mavsdk = pytest.importorskip("mavsdk", minversion="4.0")
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan  # noqa: E402
from mavsdk.plugins.telemetry import Telemetry  # noqa: E402

from tests.e2e.test_mavsdk import mavsdk_system  # noqa: E402

pytestmark = pytest.mark.e2e

SUBSCRIPTIONS = (
    "odometry", "imu", "altitude", "actuator_output_status", "unix_epoch_time",
    "scaled_pressure", "ground_truth", "battery",
)  # fmt: skip


def test_telemetry_subscriptions_deliver_and_a_mission_with_speeds_flies(tmp_path) -> None:
    api = free_udp_port()
    with quadsil_stack(tmp_path, api_port=api, seed=5), mavsdk_system(api) as system:
        tel, action, mission = Telemetry(system), Action(system), Mission(system)
        got: dict[str, object] = {}
        lock = threading.Lock()

        def keep(name: str):
            def cb(value, *_):
                with lock:
                    got[name] = value

            return cb

        handles = [getattr(tel, f"subscribe_{n}")(keep(n)) for n in SUBSCRIPTIONS]
        tel.set_rate_ground_truth(5.0)
        tel.set_rate_actuator_output_status(5.0)

        def all_there():
            with lock:
                return all(n in got for n in SUBSCRIPTIONS)

        wait_for(all_there, 30, f"every subscription of {SUBSCRIPTIONS}", poll=0.2)
        with lock:
            g = dict(got)
        assert g["unix_epoch_time"] > 1.6e15  # us since 1970, after 2020
        assert g["altitude"].altitude_amsl_m == pytest.approx(488.0, abs=1.0)
        assert g["battery"].voltage_v == pytest.approx(16.8)
        assert g["battery"].remaining_percent == pytest.approx(100.0)
        assert g["imu"].acceleration_frd.down_m_s2 == pytest.approx(-9.81, abs=0.6)
        assert g["scaled_pressure"].absolute_pressure_hpa == pytest.approx(955.6, abs=3.0)
        assert g["ground_truth"].latitude_deg == pytest.approx(47.397742, abs=1e-4)
        assert g["ground_truth"].absolute_altitude_m == pytest.approx(488.0, abs=1.0)
        od = g["odometry"]
        assert math.isfinite(od.position_body.x_m)
        assert math.hypot(od.q.w, od.q.x, od.q.y, od.q.z) == pytest.approx(1.0, abs=1e-3)
        assert len(g["actuator_output_status"].actuator) > 0
        for n, h in zip(SUBSCRIPTIONS, handles, strict=True):
            getattr(tel, f"unsubscribe_{n}")(h)

        # MAVSDK's mission example: waypoints with speeds (DO_CHANGE_SPEED items), around a
        # known home (NaN until HOME_POSITION has come; the subscriptions may all be there first)
        home = known_home(tel)
        north = 4.0 / 111_111.0  # 4 m in degrees of latitude

        def item(dn: float, speed: float) -> MissionItem:
            return MissionItem(
                latitude_deg=home.latitude_deg + dn * north, longitude_deg=home.longitude_deg,
                relative_altitude_m=3.0, speed_m_s=speed, is_fly_through=True,
                gimbal_pitch_deg=math.nan, gimbal_yaw_deg=math.nan,
                camera_action=MissionItem.CameraAction.NONE, loiter_time_s=math.nan,
                camera_photo_interval_s=math.nan, acceptance_radius_m=1.0, yaw_deg=math.nan,
                camera_photo_distance_m=math.nan, vehicle_action=MissionItem.VehicleAction.NONE,
            )  # fmt: skip

        mission.upload_mission(MissionPlan([item(0.0, 3.0), item(1.0, 2.0)]))
        wait_for(lambda: tel.health().is_armable, 40, "armable", poll=0.2)
        action.arm()
        mission.start_mission()
        try:
            wait_for(mission.is_mission_finished, 120, "MAVSDK: mission finished", poll=0.5)
        except TimeoutError:
            pr, p = mission.mission_progress(), tel.position()
            raise AssertionError(
                f"mission not finished: progress {pr.current}/{pr.total}, relative altitude "
                f"{p.relative_altitude_m:.2f} m, {(p.latitude_deg - home.latitude_deg) / north:.2f}"
                " of the way north"
            ) from None
        p = tel.position()
        assert p.relative_altitude_m == pytest.approx(3.0, abs=0.5)
        assert (p.latitude_deg - home.latitude_deg) / north == pytest.approx(1.0, abs=0.2)
