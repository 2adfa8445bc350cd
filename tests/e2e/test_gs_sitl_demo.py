"""`gs sitl` (launch, ready, endpoints, clean stop on Ctrl-C) and `gs demo` (the whole run)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from quadsil import supervise
from tests.conftest import free_tcp_port, free_udp_port

pytestmark = pytest.mark.e2e
ROOT = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, MAVLINK20="1", COLUMNS="160", PYTHONUNBUFFERED="1")


def _gs(*args: str) -> list[str]:
    return [sys.executable, "-m", "groundstation", *args]


def _udp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def test_sitl_starts_both_and_stops_both_on_ctrl_c(tmp_path) -> None:
    plant, gcs, vgcs, z = free_udp_port(), free_udp_port(), free_udp_port(), free_tcp_port()
    logs = tmp_path / "logs"
    p = supervise.spawn(
        _gs("--timeout", "60", "sitl", "--speed-factor", "max", "--plant-port", str(plant),
            "--gcs-port", str(gcs),
            "--vehicle-gcs-port", str(vgcs), "--zenoh-port", str(z), "--api-port", "0",
            "--log-dir", str(logs)),
        cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        lines = []
        end = time.monotonic() + 90
        assert p.stdout is not None
        while time.monotonic() < end:
            line = p.stdout.readline()
            if not line:
                break
            lines.append(line)
            if "Ctrl-C stops" in line:
                break
        text = "".join(lines)
        assert "SIL stack ready" in text, text + (p.stdout.read() if p.poll() is not None else "")
        assert f"udpin:127.0.0.1:{gcs}" in text and f"tcp/127.0.0.1:{z}" in text
        # the vehicle is there, on the printed endpoint
        cmd = _gs("--link", f"udpin:127.0.0.1:{gcs}", "status", "--json")
        r = subprocess.run(cmd, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        assert json.loads(r.stdout)["armed"] is False
    finally:
        out = supervise.finish(p, 30.0, signal.SIGINT)
    assert p.returncode == 0, out
    assert "stopped" in out
    # both children stopped cleanly (their own shutdown lines) and released their ports
    assert "simplant: stats" in (logs / "simplant.log").read_text()
    assert "autopilot: stopped" in (logs / "autopilot.log").read_text()
    assert _udp_free(plant) and _udp_free(vgcs)


@pytest.mark.slow
def test_demo_writes_a_complete_run_folder(tmp_path) -> None:
    run = tmp_path / "demo"
    r = subprocess.run(_gs("demo", "--out", str(run)), cwd=ROOT, env=ENV,
                       capture_output=True, text=True, timeout=400)  # fmt: skip
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert f"run folder: {run.resolve()}" in r.stdout
    for f in ("flight.tlog", "flight.telemetry.jsonl", "summary.json", "flight_metrics.json"):
        assert (run / f).stat().st_size > 0, f
    pngs = sorted(p.name.removeprefix("flight_") for p in run.glob("*.png"))
    kinds = ["attitude", "error", "inputs", "observer", "path3d", "tracking"]
    assert set(pngs) >= {f"{k}.png" for k in kinds}, pngs
    m = json.loads((run / "flight_metrics.json").read_text())
    segs = {s["name"].removeprefix("trajectory "): s for s in m["segments"]}
    assert {"paper", "circle", "takeoff", "land"} <= set(segs), list(segs)
    # the paper trajectory's nominal 20 s; tracked under the paper's disturbances
    assert segs["paper"]["duration_s"] == pytest.approx(20.0, abs=0.5)
    assert segs["paper"]["rms_norm_m"] < 0.15 and segs["circle"]["rms_norm_m"] < 0.15
    # no moment at its limit from the take-off's spool-up on the ground, nor from touchdown to
    # the disarm (issue #15): the ground neither winds the controller up nor is pushed against
    for name in ("takeoff", "land"):
        assert segs[name]["saturated_fraction"][1:] == [0.0, 0.0, 0.0], (name, segs[name])
    # the landed vehicle reads 0 above home (issue #14): home is the settled estimate at
    # arming; the estimate's vertical wander over the ~65 s flight stays within 0.1 m
    home = last = None
    for line in (run / "flight.telemetry.jsonl").read_text().splitlines():
        d = json.loads(line).get("payload", {})
        if d.get("topic") == "status" and d.get("armed") and home is None:
            home = d["home_m"]
        if d.get("topic") == "state":
            last = d["estimate"]["position_m"]
    assert home is not None and last is not None
    assert abs(last[2] - home[2]) < 0.1, (last, home)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["exit_codes"] == {"autopilot": 0, "simplant": 0}
    assert summary["mavlink_messages"] > 1000 and summary["telemetry_samples"] > 10_000
