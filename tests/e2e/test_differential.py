"""One set of scenarios, four vehicles: quadsil's autopilot holds to PX4's observable behaviour.

Targets: (a) quadsil (`gs sitl` stack: simplant + autopilot, lockstep), (b) PX4 SITL with its
own physics (SIH), (c) PX4 on simplant (`gs sitl --autopilot px4`'s launcher, lockstep),
(d) ArduCopter SITL. Each is booted once for the module; the same checks run on all:
HEARTBEAT and SYS_STATUS fields, COMMAND_ACK for an unsupported command, PARAM_VALUE
semantics, the mission protocol, message intervals, arming refused and accepted, take-off
altitude, goto within 0.5 m, mode reports, landing and auto-disarm.

Where quadsil differs from PX4 on purpose, the difference is in `INTENDED` (and in
docs/mavlink.md, "quadsil and PX4"): a test asserts the documented behaviour, so an
undocumented difference fails. ArduPilot is a different dialect; its differences from PX4
are its own (`ARDUPILOT`) and are there to show gs handles both.

Driven through gs's own client (groundstation.link/commands), which is what is tested for
the dialects; the checks read the vehicle's raw messages.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from groundstation import commands, dialects, mission, params
from groundstation.link import GsError, VehicleLink
from tests import peers
from tests.conftest import free_tcp_port, free_udp_port

pytestmark = pytest.mark.e2e

QUADSIL, PX4_SIH, PX4_SIMPLANT, ARDU = "quadsil", "px4_sih", "px4_simplant", "arducopter"
TARGETS = [QUADSIL, PX4_SIH, PX4_SIMPLANT, ARDU]

# quadsil vs PX4, on purpose (docs/mavlink.md lists each with its reason).
INTENDED = {
    "land_on_ground": "quadsil refuses LAND/RTL on the ground (DENIED: not flying); PX4 "
    "accepts the mode, then refuses to arm in it",
    "stream_clock": "quadsil's stream rates are wall-clock Hz; PX4's run on its own "
    "(simulated) clock",
}
# ArduPilot's own dialect: mode numbers, C-cast parameters, GUIDED takeoff, mission item 0
# is home, telemetry only once asked for.
ARDUPILOT = {"autopilot": 3, "float_param": ("WPNAV_SPEED", 1000.0, 750.0)}

TAKEOFF_M = 3.0
TAKEOFF_TOL_M = 0.3  # each autopilot's altitude hold after its climb (baro + EKF)
GOTO_NEU = (2.0, -1.0, 3.0)
GOTO_TOL_M = 0.5  # the bound
PX4_SPEED = 1.0  # PX4_SIM_SPEED_FACTOR: faster starves PX4 on a loaded 2-core machine
ARDU_SPEEDUP = 10.0


@dataclass
class Target:
    name: str
    url: str
    autopilot: int
    float_param: tuple[str, float, float]  # (name, default, another value)
    link: VehicleLink | None = None

    def open(self) -> VehicleLink:
        if self.link is None:
            # ArduCopter opens its TCP port a moment after it starts
            self.link = peers.wait_for(self._connect, 30.0, 0.2, f"{self.url} to accept")
            self.link.wait_heartbeat(60.0)
            # booted: MAV_STATE_STANDBY (PX4 says UNINIT while it starts, ArduPilot BOOT)
            hb = self.link.wait_for(lambda m: m.system_status == 3, "HEARTBEAT", 90.0)
            assert hb is not None, f"{self.name}: never in MAV_STATE_STANDBY"
            # and a home (GPS fix, EKF origin): ArduPilot needs ~40 s of its time for it
            lk = self.link
            home = peers.wait_for(
                lambda: lk.request_message(242, "HOME_POSITION", 1.0), 90.0, 0.5, "a home"
            )
            assert home.latitude != 0
            self.link.drain(1.0)
        return self.link

    def _connect(self) -> VehicleLink | None:
        try:
            return VehicleLink(self.url, None, 15.0, fallback=False, quiet=True)
        except GsError:
            return None


@contextlib.contextmanager
def quadsil_stack(tmp: Path, api_port: int | None = None, seed: int = 3) -> Iterator[str]:
    """`gs sitl`'s stack (simplant + autopilot, lockstep, ground start) on free ports; yields
    the GCS link URL. api_port: where the API link sends (MAVSDK listens there)."""
    from groundstation.sitl import Sitl, SitlConfig

    cfg = SitlConfig(
        scenario="hover", seed=seed, plant_port=free_udp_port(), gcs_port=free_udp_port(),
        api_port=api_port, gcs_bind_port=free_udp_port(), api_bind_port=free_udp_port(),
        zenoh_port=free_tcp_port(), log_dir=tmp / "logs",
    )  # fmt: skip
    sitl = Sitl(cfg).start()
    try:
        yield cfg.gcs_listen_url
    finally:
        sitl.stop()


def _quadsil(tmp: Path) -> Iterator[Target]:
    with quadsil_stack(tmp) as url:
        yield Target(QUADSIL, url, 12, ("MIS_TAKEOFF_ALT", 2.5, 4.0))


def _px4_simplant(tmp: Path) -> Iterator[Target]:
    """PX4 SITL on simplant (`gs sitl --autopilot px4`'s launcher), lockstep, ground start.
    It shares PX4 SIH's instance: `target` is a module-scoped parametrised fixture, so pytest
    tears one target down before it sets up the next (only one holds the ports at a time)."""
    from groundstation.sitl_px4 import Px4Sitl, Px4SitlConfig

    cfg = Px4SitlConfig(instance=peers.INSTANCES["px4_differential"], log_dir=tmp / "logs",
                        peers=peers.require_px4(), speed_factor="max", seed=4)  # fmt: skip
    with Px4Sitl(cfg) as sitl:
        sitl.wait_ready(60.0)
        yield Target(PX4_SIMPLANT, cfg.api_url, 12, ("MIS_TAKEOFF_ALT", 2.5, 4.0))


@pytest.fixture(scope="module")
def target(request, tmp_path_factory) -> Iterator[Target]:
    name = request.param
    tmp = tmp_path_factory.mktemp(name)
    if name == QUADSIL:
        gen = _quadsil(tmp)
        t = next(gen)
    elif name == PX4_SIH:
        i = peers.INSTANCES["px4_differential"]
        gen = None
        cm = peers.px4("sihsim_quadx", i, tmp, speed_factor=PX4_SPEED)
        cm.__enter__()
        t = Target(PX4_SIH, f"udpin:127.0.0.1:{14540 + i}", 12, ("MIS_TAKEOFF_ALT", 2.5, 4.0))
    elif name == PX4_SIMPLANT:
        gen = _px4_simplant(tmp)
        t = next(gen)
    else:
        i = peers.INSTANCES["arducopter_differential"]
        gen = None
        cm = peers.arducopter(i, tmp, speedup=ARDU_SPEEDUP)
        cm.__enter__()
        t = Target(ARDU, f"tcp:127.0.0.1:{5760 + 10 * i}", 3, ARDUPILOT["float_param"])
    try:
        yield t
    finally:
        if t.link is not None:
            t.link.close()
        if gen is not None:
            gen.close()
        else:
            cm.__exit__(None, None, None)


all_targets = pytest.mark.parametrize("target", TARGETS, indirect=True)


@all_targets
def test_heartbeat_and_sys_status(target: Target) -> None:
    lk = target.open()
    hb = lk.last["HEARTBEAT"]
    assert hb.type == 2  # MAV_TYPE_QUADROTOR
    assert hb.autopilot == target.autopilot
    assert hb.mavlink_version == 3
    assert hb.base_mode & 1  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & 128  # disarmed on the ground
    assert hb.system_status == 3  # MAV_STATE_STANDBY
    sys_ = lk.recv("SYS_STATUS", 10.0)
    assert sys_ is not None
    need = 1 | 2 | 4 | 8 | 32  # gyro, accel, mag, baro, GPS
    assert sys_.onboard_control_sensors_present & need == need
    assert sys_.voltage_battery > 0 and 0 <= sys_.battery_remaining <= 100


@all_targets
def test_an_unsupported_command_is_acked_unsupported(target: Target) -> None:
    lk = target.open()
    res = lk.command_long(40000, [])  # no such MAV_CMD
    assert res.result_name == "UNSUPPORTED"
    assert res.attempts == 1  # answered at once, not after a timeout


@all_targets
def test_param_value_semantics(target: Target) -> None:
    lk = target.open()
    lk.mav.param_request_read_send(lk.target_system, 1, b"", 0)
    first = lk.wait_for(lambda m: m.param_index == 0, "PARAM_VALUE", 10.0)
    assert first is not None and first.param_count > 10
    # an unknown name gets no answer (both PX4 and ArduPilot stay silent)
    lk.mav.param_request_read_send(lk.target_system, 1, b"NO_SUCH_PARAM", -1)
    assert lk.wait_for(lambda m: m.param_id == "NO_SUCH_PARAM", "PARAM_VALUE", 1.5) is None
    name, default, other = target.float_param
    assert params.get(lk, name) == pytest.approx(default)
    echo_index = lk.last["PARAM_VALUE"].param_index
    assert params.set_(lk, name, other) == pytest.approx(other)
    m = lk.last["PARAM_VALUE"]
    assert m.param_count == first.param_count and m.param_index == echo_index
    assert params.set_(lk, name, default) == pytest.approx(default)


@all_targets
def test_mission_protocol(target: Target) -> None:
    lk = target.open()
    items = mission.waypoints_from_neu([(0, 0, 3), (5, 0, 3), (5, 5, 3)], commands.home(lk))
    mission.upload(lk, items)  # raises unless MISSION_ACK ACCEPTED
    back = mission.download(lk)
    assert len(back) == len(items)
    # ArduPilot keeps item 0 as home (it overwrites what was sent there)
    for a, b in zip(items[1:], back[1:], strict=True):
        assert b.command == a.command
        assert (b.lat_deg, b.lon_deg) == pytest.approx((a.lat_deg, a.lon_deg), abs=2e-7)
        assert b.alt_m == pytest.approx(a.alt_m, abs=0.01)
    mission.clear(lk)
    assert len(mission.download(lk)) in (0, 1)  # ArduPilot: home stays


@all_targets
def test_message_interval(target: Target) -> None:
    """SET_MESSAGE_INTERVAL ATTITUDE 5 Hz: the rate seen, in the vehicle's own time (PX4,
    ArduPilot) or wall time (quadsil, INTENDED["stream_clock"])."""
    lk = target.open()
    res = lk.command_long(511, [30, 200_000])
    assert res.ok, res.describe()
    lk.drain(0.5)
    t0w, n, first, last = time.monotonic(), 0, None, None
    while time.monotonic() - t0w < 4.0:
        m = lk.recv("ATTITUDE", 1.0)
        if m is None:
            continue
        n += 1
        first = first if first is not None else m.time_boot_ms
        last = m.time_boot_ms
    assert n > 2 and first is not None and last is not None
    if target.name == QUADSIL:
        rate = n / (time.monotonic() - t0w)
    else:
        rate = (n - 1) / ((last - first) / 1000.0)
    assert 3.0 < rate < 7.0, (rate, n)
    lk.command_long(511, [30, 0])  # back to the default


@all_targets
def test_arming_refused_in_land_mode(target: Target) -> None:
    lk = target.open()
    d = dialects.of(lk)
    land = "AUTO.LAND" if d is dialects.PX4 else "LAND"
    res = lk.command_long(176, d.lookup_mode(land)[1])
    if target.name == QUADSIL:
        assert res.result_name == "DENIED", INTENDED["land_on_ground"]
    else:
        assert res.ok
        commands.wait_mode(lk, land, 5.0)
        try:
            arm = lk.command_long(400, [1])
            assert not arm.ok, arm.describe()
            # with a reason: PX4 may send its STATUSTEXT just after the COMMAND_ACK (seen on
            # simplant in lockstep), so it is looked for a moment longer
            why = arm.texts or lk.wait_for(lambda m: "rming" in m.text, "STATUSTEXT", 3.0)
            assert why, f"{arm.describe()}: refused without a reason"
        finally:  # leave LAND whatever happened: the next tests arm
            commands.set_mode(lk, d.hold_mode)
    assert not commands.is_armed(lk.wait_heartbeat())


def _rel_alt(lk: VehicleLink) -> float:
    m = lk.recv("GLOBAL_POSITION_INT", 5.0)
    assert m is not None
    return m.relative_alt / 1000.0


@all_targets
def _known_px4_sih_failure(target: Target, body, what: str) -> None:
    """Run `body`; on PX4 SIH only, an assertion failure is xfail: SIH's own physics (its
    take-off reaches 1.4-2.3 of 3 m; its IMU reads -10.4 to -10.6 m/s2 at rest). The same
    checks pass on PX4 flying simplant, so they are SIH's, not the checks' or quadsil's.
    Every other target, and any other error, fails as usual."""
    try:
        body()
    except AssertionError as e:
        if target.name == "px4_sih":
            pytest.xfail(f"{what}: {e}")
        raise


@all_targets
def test_arm_takeoff_goto_land_disarm(target: Target) -> None:
    _known_px4_sih_failure(target, lambda: _arm_takeoff_goto_land_disarm(target),
                           "PX4 SIH takeoff/goto/land")  # fmt: skip


def _arm_takeoff_goto_land_disarm(target: Target) -> None:
    lk = target.open()
    d = dialects.of(lk)
    commands.arm(lk, wait_s=90.0)
    commands.takeoff(lk, TAKEOFF_M)
    commands.wait_takeoff_done(lk, 60.0)
    lk.drain(1.0)
    assert _rel_alt(lk) == pytest.approx(TAKEOFF_M, abs=TAKEOFF_TOL_M + 0.2)
    assert commands.current_mode(lk) == d.hold_mode  # mode report after the climb
    commands.goto(lk, *GOTO_NEU, None)

    def there(m) -> bool:
        hp = lk.last.get("HOME_POSITION")
        if hp is None:
            return False
        p = (m.x - hp.x, m.y - hp.y, hp.z - m.z)
        return math.dist(p, GOTO_NEU) < GOTO_TOL_M and math.hypot(m.vx, m.vy) < 0.2

    commands.home_local_ned(lk)  # HOME_POSITION cached
    assert lk.wait_for(there, "LOCAL_POSITION_NED", 60.0) is not None
    commands.land(lk)
    commands.wait_disarmed(lk, 90.0)  # landing detected, disarmed by the vehicle itself
    assert abs(_rel_alt(lk)) < 0.5


MAVSDK_STREAMS = (
    "SYSTEM_TIME", "ALTITUDE", "VFR_HUD", "ODOMETRY", "HIGHRES_IMU", "SCALED_PRESSURE",
    "BATTERY_STATUS", "ESTIMATOR_STATUS", "ACTUATOR_OUTPUT_STATUS", "HIL_STATE_QUATERNION",
)  # fmt: skip


@pytest.mark.parametrize("target", [QUADSIL, PX4_SIH, PX4_SIMPLANT], indirect=True)
def test_the_streams_mavsdk_subscribes_to(target: Target) -> None:
    """What MAVSDK's Telemetry reads on PX4, field by field against the position messages
    of the same vehicle (on the ground, disarmed). ArduPilot sends its own set."""
    _known_px4_sih_failure(target, lambda: _streams_mavsdk_subscribes_to(target),
                           "PX4 SIH streams")  # fmt: skip


def _streams_mavsdk_subscribes_to(target: Target) -> None:
    lk = target.open()
    for msg_id in (375, 115):  # ACTUATOR_OUTPUT_STATUS, HIL_STATE_QUATERNION: on request
        assert lk.command_long(511, [msg_id, 200_000]).ok
    seen: dict[str, object] = {}
    end = time.monotonic() + 10.0
    while time.monotonic() < end and not all(k in seen for k in MAVSDK_STREAMS):
        m = lk.recv(None, 0.5)
        if m is not None and m.get_type() in MAVSDK_STREAMS:
            seen[m.get_type()] = m
    assert set(MAVSDK_STREAMS) <= set(seen), set(MAVSDK_STREAMS) - set(seen)
    gp, lp = lk.last["GLOBAL_POSITION_INT"], lk.last["LOCAL_POSITION_NED"]
    amsl, rel = gp.alt / 1000.0, gp.relative_alt / 1000.0
    s = seen
    assert s["SYSTEM_TIME"].time_unix_usec > 1.6e15  # a real epoch (after 2020)
    assert s["ALTITUDE"].altitude_amsl == pytest.approx(amsl, abs=0.5)
    assert s["ALTITUDE"].altitude_relative == pytest.approx(rel, abs=0.5)
    assert s["VFR_HUD"].alt == pytest.approx(amsl, abs=0.5)
    assert s["VFR_HUD"].groundspeed < 0.5 and 0 <= s["VFR_HUD"].heading < 360
    od = s["ODOMETRY"]
    assert od.frame_id == 1 and od.child_frame_id == 1
    assert (od.x, od.y, od.z) == pytest.approx((lp.x, lp.y, lp.z), abs=0.3)
    imu = s["HIGHRES_IMU"]
    assert imu.zacc == pytest.approx(-9.81, abs=0.6)  # at rest: specific force up (FRD -z)
    p_hpa = s["SCALED_PRESSURE"].press_abs
    isa_hpa = 1013.25 * (1.0 - 0.0065 * amsl / 288.15) ** 5.255876
    assert p_hpa == pytest.approx(isa_hpa, abs=3.0)  # ~25 m of altitude
    if target.name == QUADSIL:
        assert imu.abs_pressure == pytest.approx(p_hpa, abs=0.5)  # hPa, as MAVLink says
    else:
        assert imu.abs_pressure == pytest.approx(100 * p_hpa, rel=0.01)  # PX4: Pa
    b = s["BATTERY_STATUS"]
    assert b.voltages[0] > 0 and 0 <= b.battery_remaining <= 100
    assert s["ESTIMATOR_STATUS"].flags & 0b111111 == 0b111111  # attitude .. vertical abs
    assert s["ACTUATOR_OUTPUT_STATUS"].active > 0
    h = s["HIL_STATE_QUATERNION"]
    assert (h.lat, h.lon) == pytest.approx((gp.lat, gp.lon), abs=20)  # ~2 m: truth vs EKF
    for msg_id in (375, 115):
        lk.command_long(511, [msg_id, 0])


@pytest.mark.parametrize("target", [PX4_SIH, PX4_SIMPLANT], indirect=True)
def test_the_flight_log_is_listed(target: Target) -> None:
    """After the flight above, LOG_ENTRY lists PX4's ULog of the session (~11 MB: the
    download itself is tested on a fake vehicle, tests/unit/test_gs_logs.py). quadsil: `gs
    sitl` starts its autopilot without --log-dir, so it serves no logs (not compared)."""
    from groundstation import logs

    entries = logs.list_logs(target.open())
    assert entries and all(e.size_bytes > 0 for e in entries), entries
