"""`gs watch`'s rendering: a pure function of the latest samples, checked without a terminal."""

from __future__ import annotations

import re
from types import SimpleNamespace

import pytest
from rich.console import Console

from groundstation.watch import (
    FLEET_COLUMNS,
    fleet_row,
    render_any,
    render_fleet,
    split_key,
    watch_endpoints,
)


def _vehicle(x: float, armed: bool = True, healthy: bool = True, late: int = 0) -> dict:
    """The latest samples of one vehicle (payloads as in docs/telemetry.md)."""
    return {
        "state": {"t_s": 12.345, "estimate": {"position_m": [x, 0.5, 2.0]}},
        "reference": {"position_m": [x + 0.03, 0.5, 2.04], "source": "AUTO.TRAJECTORY"},
        "status": {"mode": "AUTO.TRAJECTORY", "armed": armed, "estimator_healthy": healthy},
        "control": {"u_applied": [7.9, 0.0, 0.0, 0.0]},
        "timing": {"late_iterations": late},
    }


def _text(group) -> str:
    c = Console(record=True, width=200, color_system=None)
    c.print(group)
    return c.export_text()


def test_split_key_takes_only_quadsil_vehicle_keys() -> None:
    assert split_key("quadsil/2/state") == (2, "state")
    assert split_key("quadsil/17/timing") == (17, "timing")
    assert split_key("quadsil/x/state") is None
    assert split_key("gs/event") is None
    assert split_key("other/1/state") is None


def test_fleet_row_field_by_field() -> None:
    row = dict(zip(FLEET_COLUMNS, fleet_row(3, _vehicle(-3.0, late=4)), strict=True))
    assert row["sysid"] == "3"
    assert row["t s"] == "+12.35"
    assert row["mode"] == "AUTO.TRAJECTORY"
    assert row["armed"] == "ARMED"
    assert row["est."] == "ok"
    assert row["position N E U m"] == "+0.5 -3.0 +2.0"  # ENU (-3, 0.5, 2): N 0.5, E -3
    assert row["|e| m"] == "+0.050"  # |(0.03, 0, 0.04)|
    assert row["u1 N"] == "+7.90"
    assert row["late"] == "4"


def test_fleet_row_of_a_vehicle_heard_only_partly() -> None:
    row = dict(zip(FLEET_COLUMNS, fleet_row(1, {"status": {"estimator_healthy": False}}),
                   strict=True))  # fmt: skip
    assert row["armed"] == "disarmed" and row["est."] == "BAD"
    assert row["position N E U m"] == "-" and row["|e| m"] == "-" and row["mode"] == "?"


def test_render_fleet_has_one_row_per_vehicle_sorted() -> None:
    latest = {3: _vehicle(3.0), 1: _vehicle(-3.0, armed=False), 2: _vehicle(0.0)}
    text = _text(render_fleet(latest, {1: 310.0, 2: 305.0, 3: 0.0}))
    assert "3 vehicles" in text
    rows = [ln for ln in text.splitlines() if "AUTO.TRAJECTORY" in ln]
    assert [ln.split("│")[1].strip() for ln in rows] == ["1", "2", "3"]
    assert "disarmed" in rows[0] and "ARMED" in rows[1] and "ARMED" in rows[2]
    assert rows[0].split("│")[-3].strip() == "310"  # the vehicle's sample rate (then link)
    assert "+0.5 -3.0 +2.0" in rows[0] and "+0.5 +3.0 +2.0" in rows[2]


def test_render_any_one_vehicle_is_the_full_view_with_its_sysid() -> None:
    text = _text(render_any({2: _vehicle(1.0)}, {2: {"state": 100.0}}))
    assert text.startswith("vehicle 2")
    assert "tracking (N E U from the local origin, m)" in " ".join(text.split())
    assert "loop timing" in text
    assert "vehicles" not in text.splitlines()[0]
    many = _text(render_any({1: _vehicle(0.0), 2: _vehicle(1.0)}, {}))
    assert "2 vehicles" in many and "tracking (world ENU, m)" not in many


def test_watch_endpoints_instance_ports_unless_given() -> None:
    opts = SimpleNamespace(zenoh_connect=[], zenoh_config=None)
    assert watch_endpoints(opts, 1) == []  # the subscriber's default, 7447
    assert watch_endpoints(opts, 3) == [
        "tcp/127.0.0.1:7447",
        "tcp/127.0.0.1:7448",
        "tcp/127.0.0.1:7449",
    ]
    given = SimpleNamespace(zenoh_connect=["tcp/127.0.0.1:9000"], zenoh_config=None)
    assert watch_endpoints(given, 3) == ["tcp/127.0.0.1:9000"]


def test_watch_shows_n_e_u_from_home_when_the_status_carries_home() -> None:
    v = _vehicle(1.0)
    v["status"]["home_m"] = [0.25, 0.1, -0.2]  # world ENU
    text = _text(render_any({1: v}, {}))
    assert "tracking (N E U from home, m)" in text
    rows = {ln.split("│")[1].strip(): ln for ln in text.splitlines() if ln.count("│") >= 4}
    assert "+0.40" in rows["N"] and "+0.75" in rows["E"] and "+2.20" in rows["U"]
    row = dict(zip(FLEET_COLUMNS, fleet_row(1, v), strict=True))
    assert row["position N E U m"] == "+0.4 +0.8 +2.2"


def test_the_autopilots_status_payload_carries_home_as_watch_reads_it() -> None:
    """The contract between autopilot.telemetry_schema and groundstation.watch: home_m is
    world ENU from the local origin, null until home is set, and a documented field."""
    from autopilot import telemetry_schema as schema
    from groundstation.watch import view_frame

    p = schema.status_payload(True, "hold", None, True, True, (0.25, 0.1, -0.2))
    assert p["home_m"] == [0.25, 0.1, -0.2]
    assert "home_m" in schema.TOPIC_FIELDS["status"]
    name, home_ned = view_frame(p)
    assert "from home" in name and home_ned == pytest.approx((0.1, 0.25, 0.2))
    p = schema.status_payload(False, "disarmed")
    assert p["home_m"] is None and "origin" in view_frame(p)[0]


# --- the MAVLink view (groundstation.watch_mavlink): a vehicle without zenoh telemetry -------
def _streaming_vehicle(port: int):
    """A fake PX4-like vehicle on udpin `port`: HEARTBEAT (FakeVehicle) and, from a thread,
    the standard messages at 10 Hz; HOME_POSITION on request, 1 m north of the local origin."""
    import threading
    import time

    from tests.unit.test_gs_protocols import FakeVehicle

    def answer(veh, m) -> None:
        if m.get_type() == "COMMAND_LONG" and m.command == 512 and int(m.param1) == 242:
            veh.mav.command_ack_send(512, 0)
            veh.mav.home_position_send(473977420, 85455940, 488000, 1.0, 0.0, 0.0,
                                       (1, 0, 0, 0), 0, 0, 0)  # fmt: skip

    veh = FakeVehicle(port, answer)
    veh.base_mode = 1 | 128  # armed
    stop = threading.Event()

    def feed() -> None:
        while not stop.is_set():
            veh.mav.local_position_ned_send(0, 3.0, 2.0, -5.0, 0.0, 0.0, 0.0)  # 5 m up
            veh.mav.attitude_send(0, 0.0, 0.0, 1.5707963, 0.0, 0.0, 0.0)  # facing east
            veh.mav.extended_sys_state_send(0, 2)  # in air
            veh.mav.sys_status_send(0, 0, 0, 250, 12100, -1, 77, 0, 0, 0, 0, 0, 0)
            veh.mav.gps_raw_int_send(0, 3, 473977420, 85455940, 488000, 0, 0, 0, 0, 10)
            stop.wait(0.1)

    t = threading.Thread(target=feed, daemon=True)
    t.start()

    def close() -> None:
        stop.set()
        t.join(2)
        veh.close()

    time.sleep(0.05)
    return close


def test_watch_falls_back_to_the_mavlink_view() -> None:
    """Issue 17: `gs watch` of a vehicle with no zenoh telemetry (PX4, ArduPilot) shows the
    MAVLink view after 2 s of zenoh silence, from the standard messages: mode, armed, landed,
    N E U from home (HOME_POSITION asked once), heading, battery, GPS."""
    from typer.testing import CliRunner

    from groundstation.cli import app
    from tests.conftest import free_tcp_port, free_udp_port

    port = free_udp_port()
    close = _streaming_vehicle(port)
    try:
        r = CliRunner().invoke(app, [
            "--link", f"udpin:127.0.0.1:{port}", "--zenoh-connect",
            f"tcp/127.0.0.1:{free_tcp_port()}", "--timeout", "3", "watch", "--duration", "2.5",
        ], env={"COLUMNS": "160"}, terminal_width=160)  # fmt: skip
    finally:
        close()
    assert r.exit_code == 0, r.output
    tail = r.output[r.output.rindex("MAVLink view") :]  # the last screen
    assert "no telemetry on zenoh for" in r.output
    for want in ("AUTO.LOITER", "ARMED", "in air", "+2.00  +2.00  +5.00",  # N E U from home
                 "+90.0", "battery 12.1 V", "77 %", "fix 3D, 10 satellites", "msg/s"):  # fmt: skip
        assert want in tail, (want, tail)
    assert re.search(r" [1-9][0-9.]* msg/s", tail), tail  # the last second's rate


def test_mavlink_view_says_stale_when_the_heartbeat_stops() -> None:
    from groundstation import commands
    from groundstation.watch_mavlink import render

    s = commands.Status(1, "PX4", "AUTO.LOITER", False, 3, (0.0, 0.0, 0.0), None, None,
                        "on ground", None, {"url": "u", "messages_per_s": 0, "loss_pct": 0},
                        [])  # fmt: skip
    assert "STALE" not in _text(render(s, None, 1.0))
    assert "STALE: no heartbeat for 2.5 s" in _text(render(s, None, 2.5))
    assert "no SYS_STATUS" in _text(render(s, None, None))
