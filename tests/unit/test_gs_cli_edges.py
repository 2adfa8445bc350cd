"""The first hour's rough edges of `gs` (issue 14): bad links, globs, help at 80 columns,
recording without zenoh, a missing scenario, the docs on signing, watch's stale mark."""

from __future__ import annotations

import math
import os
import re
import time
from pathlib import Path
from types import SimpleNamespace

os.environ.setdefault("MAVLINK20", "1")

import pytest
from rich.console import Console
from typer.testing import CliRunner

from groundstation.cli import app
from groundstation.cli.param import name_matches
from groundstation.link import GsError, check_url
from groundstation.record import Recorder
from groundstation.watch import AGE_OUT_S, STALE_S, age_out, render_any, run_watch
from tests.conftest import free_tcp_port

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("url", ["udpin:127.0.0.1:99999", "bogus://x", "udpout:127.0.0.1", "x"])
def test_a_bad_link_is_a_usage_error_without_traceback(url) -> None:
    r = CliRunner().invoke(app, ["--link", url, "--timeout", "0.3", "status"])
    assert r.exit_code == 2, r.output
    assert "bad link" in r.output and "HOST:PORT" in r.output
    assert r.exception is None or isinstance(r.exception, SystemExit)
    assert "Traceback" not in r.output and "invalid literal" not in r.output


def test_good_links_pass_the_check() -> None:
    for url in ("udpin:127.0.0.1:14550", "udpout:127.0.0.1:18570", "tcp:localhost:5760",
                "tcpin:0.0.0.0:5760", "/dev/ttyACM0,57600", "COM3"):  # fmt: skip
        check_url(url)


def test_param_list_pattern_globs_and_substrings() -> None:
    assert name_matches("MPC_XY_VEL_MAX", "MPC*") and name_matches("MPC_XY_VEL_MAX", "mpc_*")
    assert name_matches("MPC_XY_VEL_MAX", "*VEL?MAX") and name_matches("MPC_XY_VEL_MAX", "XY")
    assert not name_matches("XMPC_A", "MPC*") and not name_matches("MIS_TAKEOFF_ALT", "MPC")


def _help(*args: str) -> str:
    env = {"COLUMNS": "80", "TERMINAL_WIDTH": "80"}
    r = CliRunner().invoke(app, [*args, "--help"], env=env, terminal_width=80)
    assert r.exit_code == 0, r.output
    return r.output


def test_help_at_80_columns_cuts_no_link_off() -> None:
    text = _help()
    assert max(len(line) for line in text.splitlines()) <= 80
    assert "…" not in text, text
    flat = re.sub(r"[\s│]+", " ", text)
    assert "udpin:127.0.0.1:14550" in flat and "18570 + sysid - 1" in flat


def test_record_without_zenoh_writes_no_jsonl(tmp_path) -> None:
    rec = Recorder(tmp_path / "r", telemetry=False)
    rec.on_sample("quadsil/1/state", {"t_s": 1.0})
    rec.mark("trajectory paper")
    rec.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.tlog"]
    assert rec.jsonl_path is None and rec.samples == 0


def test_a_missing_scenario_lists_the_packaged_ones() -> None:
    from simplant.config import ConfigError, load_scenario

    with pytest.raises(ConfigError) as e:
        load_scenario("no-such-scenario")
    packaged = sorted(p.stem for p in (ROOT / "scenarios").glob("*.toml"))
    assert "no such scenario file" in str(e.value)
    assert ", ".join(packaged) in str(e.value) and "hover" in packaged


def test_docs_agree_with_the_code_on_signing() -> None:
    gs_doc = (ROOT / "docs/groundstation.md").read_text()
    for opt in ("--link", "--sysid", "--zenoh-config", "--zenoh-connect", "--timeout",
                "--signing-key"):  # fmt: skip
        assert f"`{opt}" in gs_doc, opt
    assert "no MAVLink signing" not in gs_doc
    mav = (ROOT / "docs/mavlink.md").read_text()
    not_supported = mav.split("## Not supported", 1)[1].split("\n## ", 1)[0]
    assert not re.search(r"(^|[ ,])signing,", not_supported)
    assert "`gs --signing-key FILE`" in mav
    r = CliRunner().invoke(app, ["--help"], env={"COLUMNS": "200"}, terminal_width=200)
    assert "--signing-key" in r.output


# --- gs watch ---------------------------------------------------------------------------------
def _text(group) -> str:
    c = Console(record=True, width=200, color_system=None)
    c.print(group)
    return c.export_text()


def _one() -> dict:
    return {"state": {"t_s": 3.0, "estimate": {"position_m": [1.0, 2.0, 3.0]}},
            "status": {"mode": "AUTO.LOITER", "armed": True}}  # fmt: skip


def test_watch_marks_a_silent_vehicle_stale_and_ages_it_out() -> None:
    assert "STALE" not in _text(render_any({1: _one()}, {}, {1: 0.2}))
    assert "STALE: no telemetry for 3.5 s" in _text(render_any({1: _one()}, {}, {1: 3.5}))
    fleet = _text(render_any({1: _one(), 2: _one()}, {}, {1: 0.1, 2: STALE_S + 1}))
    rows = {line.split("│")[1].strip(): line for line in fleet.splitlines() if "AUTO" in line}
    assert "STALE" in rows["2"] and "STALE" not in rows["1"]
    latest, seen = {1: _one(), 2: _one()}, {1: 100.0, 2: 100.0 - AGE_OUT_S}
    ages = age_out(latest, seen, now=100.5)
    assert list(latest) == [1] and ages == {1: 0.5}
    age_out(latest, seen, now=100.0 + AGE_OUT_S)
    assert latest == {} and "no vehicle heard" in _text(render_any(latest, {}, {}))


def test_watch_says_how_long_it_really_waited() -> None:
    opts = SimpleNamespace(sysid=1, zenoh_config=None, timeout=1.5,
                           zenoh_connect=[f"tcp/127.0.0.1:{free_tcp_port()}"])  # fmt: skip
    t0 = time.monotonic()
    with pytest.raises(GsError, match="no telemetry on zenoh") as e:
        run_watch(opts, None, 4.0, Console(file=open(os.devnull, "w")))  # noqa: SIM115
    waited = time.monotonic() - t0
    said = float(re.search(r"within ([0-9.]+) s", str(e.value)).group(1))
    assert said >= 1.5 and waited >= said - 0.05
    assert waited - said < 1.0  # what is said is what was waited (zenoh's close aside)


# --- frames: gs status is N E U from home, as the commands -------------------------------------
def test_userframe_conversions() -> None:
    from groundstation import userframe

    assert userframe.neu_from_ned((1.0, 2.0, -3.0)) == (1.0, 2.0, 3.0)
    assert userframe.neu_from_ned((1.0, 2.0, -3.0), (0.5, 0.5, 0.2)) == (0.5, 1.5, 3.2)
    assert userframe.neu_from_enu((2.0, 1.0, 3.0)) == (1.0, 2.0, 3.0)  # ENU x east
    assert userframe.heading_deg(0.0) == pytest.approx(90.0)  # psi 0 faces east
    assert userframe.heading_deg(math.pi / 2) == pytest.approx(0.0)  # north


def test_status_position_is_from_home_not_from_the_local_origin() -> None:
    from groundstation import commands
    from groundstation.link import VehicleLink
    from tests.conftest import free_udp_port
    from tests.unit.test_gs_protocols import FakeVehicle

    def answer(veh, m) -> None:  # REQUEST_MESSAGE(HOME_POSITION): home 0.27 m north of 0
        if m.get_type() == "COMMAND_LONG" and m.command == 512 and int(m.param1) == 242:
            veh.mav.command_ack_send(512, 0)
            veh.mav.home_position_send(473977420, 85455940, 488000, 0.27, 0.05, 0.19,
                                       (1, 0, 0, 0), 0, 0, 0)  # fmt: skip

    port = free_udp_port()
    link = VehicleLink(f"udpin:127.0.0.1:{port}", 1, 3.0, fallback=False)
    veh = FakeVehicle(port, answer)
    try:
        link.wait_heartbeat(3.0)
        veh.mav.local_position_ned_send(0, 0.27, 0.05, 0.19, 0.0, 0.0, 0.0)  # at rest at home
        s = commands.status(link, listen_s=0.5)
    finally:
        veh.close()
        link.close()
    assert s.position_frame == "N E U from home"
    assert s.position_neu_m == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)


def test_gs_sitl_passes_the_flight_log_folder(monkeypatch, tmp_path) -> None:
    """Issue 17: `gs sitl` has the autopilot write its ULogs to LOG_DIR/log (PX4 SITL's
    log/), where `gs log list/download` finds them; --no-flight-log leaves them out."""
    import groundstation.sitl as sitl

    seen = []
    monkeypatch.setattr(sitl, "run_sitl", lambda cfg, *a: seen.append(cfg))
    for extra in ([], ["--no-flight-log"]):
        r = CliRunner().invoke(app, ["sitl", "--log-dir", str(tmp_path), *extra])
        assert r.exit_code == 0, r.output
    on, off = seen
    assert on.flight_log and not off.flight_log

    def log_dir(cfg) -> str | None:
        a = cfg.autopilot_args()
        return a[a.index("--log-dir") + 1] if "--log-dir" in a else None

    assert log_dir(on) == str(tmp_path / "log") and log_dir(off) is None
    assert log_dir(on.instance(1)) == str(tmp_path / "1" / "log")  # a fleet's vehicle 1
