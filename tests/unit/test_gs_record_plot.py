"""gs record's file formats and gs plot's metrics, on synthetic data with known answers."""

from __future__ import annotations

import json
import math
import os
import time

os.environ["MAVLINK20"] = "1"

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common

from groundstation import offboard, plot
from groundstation.link import GsError
from groundstation.record import Recorder, read_jsonl


def _write_flight(path, offset_x: float = 0.1) -> None:
    """10 s: hover 0..4 s, then a 'trajectory' (generic source, named by a gs/event mark).
    Truth sits offset_x east of the reference; u1 commanded 10 N, applied 9 N for t < 1 s."""
    lines = []

    def put(topic, t, **payload):
        payload.update(t_s=round(t, 4), topic=topic)
        lines.append(json.dumps({"wall_s": 0.0, "key": f"quadsil/1/{topic}", "payload": payload}))

    lines.append(
        json.dumps({"key": "gs/event", "payload": {"event": "trajectory paper", "t_s": 3.99}})
    )
    for k in range(1001):  # state at 100 Hz
        t = k / 100
        ref = [math.sin(t), 0.5 * t, 2.0]
        pos = [ref[0] + offset_x, ref[1], ref[2]]
        put("state", t, estimate={"position_m": pos, "euler_rad": [0, 0, 0]},
            truth={"position_m": pos})  # fmt: skip
        if k % 2 == 0:  # 50 Hz
            src = "AUTO.LOITER" if t < 4.0 else "AUTO.TRAJECTORY"
            put("reference", t, source=src, position_m=ref, yaw_rad=0.0)
            sat = t < 1.0
            put("control", t, u_commanded=[10.0 if sat else 8.0, 0, 0, 0],
                u_applied=[9.0 if sat else 8.0, 0, 0, 0], internals={"phi_d": 0.0})  # fmt: skip
            put("observer", t, signals={"D_t_hat": [math.sin(t), 0, 0], "D_tau_hat": [0, 0, None]})
    path.write_text("\n".join(lines) + "\n" + '{"key": "quadsil/1/state", "payl')  # torn tail


def test_plot_metrics_and_figures(tmp_path) -> None:
    _write_flight(tmp_path / "f.telemetry.jsonl")
    res = plot.plot_log(tmp_path / "f")
    m = res.metrics
    assert m["position_source"] == "truth"
    fl = m["flight"]
    # the reference is linear between 50 Hz samples: interpolation error of sin is < 1e-4 m
    assert fl["rmse_m"] == pytest.approx([0.1, 0.0, 0.0], abs=2e-4)
    assert fl["max_norm_m"] == pytest.approx(0.1, abs=2e-4)
    assert fl["saturated_fraction"][0] == pytest.approx(0.1, abs=0.01)
    assert fl["saturated_fraction"][1:] == [0.0, 0.0, 0.0]
    names = [s["source"] for s in m["segments"]]
    assert names == ["AUTO.LOITER", "paper"]
    assert m["segments"][1]["duration_s"] == pytest.approx(6.0, abs=0.03)
    assert "saturated_fraction" in m["segments"][0]
    kinds = sorted(p.name for p in res.figures)
    assert kinds == [f"f_{k}.png" for k in ("attitude", "error", "inputs", "observer", "tracking")]
    for p in res.figures:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000
    assert json.loads(res.metrics_path.read_text())["flight"]["rmse_m"] == fl["rmse_m"]


def test_plot_errors(tmp_path) -> None:
    with pytest.raises(GsError, match="no such recording"):
        plot.plot_log(tmp_path / "missing")
    (tmp_path / "e.telemetry.jsonl").write_text('{"key": "quadsil/1/timing", "payload": {}}\n')
    with pytest.raises(GsError, match="no state, reference or control"):
        plot.plot_log(tmp_path / "e.telemetry.jsonl")


def test_recorder_tlog_is_readable_by_pymavlink_and_flushed_while_open(tmp_path) -> None:
    rec = Recorder(tmp_path / "r")
    mav = common.MAVLink(None, srcSystem=1, srcComponent=1)
    msgs = [
        mav.heartbeat_encode(2, 12, 129, 0x03040000, 4),
        mav.local_position_ned_encode(1234, 1.0, 2.0, -3.0, 0.1, 0.2, -0.3),
    ]
    for m in msgs:
        m.pack(mav)
        rec.on_mavlink(m)
    rec.on_sample("quadsil/1/status", {"t_s": 1.5, "armed": True})
    rec.mark("trajectory circle")
    time.sleep(1.0)  # the flusher, not close(), must have written it
    assert rec.tlog_path.stat().st_size > 0
    log = mavutil.mavlink_connection(str(rec.tlog_path), dialect="common")
    got = [log.recv_match(), log.recv_match()]
    log.close()
    assert [g.get_type() for g in got] == ["HEARTBEAT", "LOCAL_POSITION_NED"]
    assert got[1].z == pytest.approx(-3.0) and got[0].custom_mode == 0x03040000
    assert abs(got[0]._timestamp - time.time()) < 5.0  # wall-clock stamp, as QGC writes
    rows = read_jsonl(rec.jsonl_path)
    assert rows[0] == ("status", {"t_s": 1.5, "armed": True})
    assert rows[1] == ("gs_event", {"event": "trajectory circle", "t_s": 1.5})
    rec.close()


def test_offboard_setpoint_file() -> None:
    sps = offboard.parse_setpoints(["# n e u yaw hold", "1 2 3", "4, 5, 6, 90, 2.5"], "f")
    assert (sps[0].up_m, sps[0].yaw_deg, sps[0].hold_s) == (3.0, None, None)
    assert (sps[1].yaw_deg, sps[1].hold_s) == (90.0, 2.5)
    for bad, match in (([], "no setpoints"), (["1 2"], "f:1"), (["1 x 3"], "not a number")):
        with pytest.raises(GsError, match=match):
            offboard.parse_setpoints(bad, "f")
