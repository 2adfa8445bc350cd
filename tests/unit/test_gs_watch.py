"""`gs watch`'s rendering: a pure function of the latest samples, checked without a terminal."""

from __future__ import annotations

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
