"""gs record's file formats and gs plot's metrics, on synthetic data with known answers."""

from __future__ import annotations

import json
import math
import os
import time

os.environ["MAVLINK20"] = "1"

import struct

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common

from groundstation import offboard, plot, plot_tlog
from groundstation.link import GsError
from groundstation.record import Recorder, read_jsonl


def _write_flight(path, offset_x: float = 0.1, t0: float = 0.0, armed_from: float = -1.0,
                  lam: bool = False) -> None:  # fmt: skip
    """10 s: hover 0..4 s, then a 'trajectory' (generic source, named by a gs/event mark).
    Truth sits offset_x east of the reference; u1 commanded 10 N, applied 9 N for t < 1 s.
    The estimate: the true position, at rest where the truth moves 0.05 m/s east, level where
    the truth is rolled 0.01 rad.
    Autopilot clock t0 + t; disarmed before armed_from; lam: anti-windup states, NN norms."""
    lines = []

    def put(topic, t, **payload):
        payload.update(t_s=round(t0 + t, 4), topic=topic)
        lines.append(json.dumps({"wall_s": 0.0, "key": f"quadsil/1/{topic}", "payload": payload}))

    lines.append(
        json.dumps({"key": "gs/event", "payload": {"event": "trajectory paper", "t_s": t0 + 3.99}})
    )
    for k in range(1001):  # state at 100 Hz
        t = k / 100
        tt = max(t, 4.0)  # a hold at the trajectory's start, then the trajectory
        ref = [math.sin(tt), 0.5 * tt, 2.0]
        pos = [ref[0] + offset_x, ref[1], ref[2]]
        put("state", t, estimate={"position_m": pos, "euler_rad": [0, 0, 0],
                                  "velocity_mps": [0.0, 0.0, 0.0]},
            truth={"position_m": pos, "euler_rad": [0.01, 0, 0],
                   "velocity_mps": [0.05, 0.0, 0.0]})  # fmt: skip
        if k % 2 == 0:  # 50 Hz
            src = "AUTO.LOITER" if t < 4.0 else "AUTO.TRAJECTORY"
            put("reference", t, source=src, position_m=ref, yaw_rad=0.0)
            sat = t < 1.0
            it = {"phi_d": 0.0, **({"lambda1": [0.1 * t, 0, 0]} if lam else {})}
            put("control", t, u_commanded=[10.0 if sat else 8.0, 0, 0, 0],
                u_applied=[9.0 if sat else 8.0, 0, 0, 0], internals=it)  # fmt: skip
            sig = {"D_t_hat": [math.sin(t), 0, 0], "D_tau_hat": [0, 0, None]}
            put("observer", t, signals={**sig, **({"W1_norm": 2.0 + t} if lam else {})})
        if k % 50 == 0:
            put("status", t, armed=t >= armed_from, mode="x")
    path.write_text("\n".join(lines) + "\n" + '{"key": "quadsil/1/state", "payl')  # torn tail


def test_plot_metrics_and_figures(tmp_path) -> None:
    _write_flight(tmp_path / "f.telemetry.jsonl")
    res = plot.plot_log(tmp_path / "f")
    m = res.metrics
    assert m["position_source"] == "truth"
    fl = m["flight"]
    # the reference is linear between 50 Hz samples: interpolation error of sin is < 1e-4 m
    assert fl["rmse_m"] == pytest.approx([0.0, 0.1, 0.0], abs=2e-4)  # N E U: 0.1 m east
    assert fl["max_norm_m"] == pytest.approx(0.1, abs=2e-4)
    assert fl["saturated_fraction"][0] == pytest.approx(0.1, abs=0.01)
    assert fl["saturated_fraction"][1:] == [0.0, 0.0, 0.0]
    assert [s["name"] for s in m["segments"]] == ["hold", "trajectory paper"]
    assert [s["source"] for s in m["segments"]] == ["AUTO.LOITER", "AUTO.TRAJECTORY"]
    assert m["segments"][1]["duration_s"] == pytest.approx(6.0, abs=0.03)
    assert "saturated_fraction" in m["segments"][0]
    kinds = sorted(p.name for p in res.figures)
    kinds_all = ("attitude", "error", "estimate", "inputs", "observer", "path3d", "tracking")
    assert kinds == [f"f_{k}.png" for k in kinds_all]
    # estimate - truth at the rows with both (N E U; roll, pitch in degrees, MAVLink's sense)
    assert m["estimate_error_rms_m"] == [0.0, 0.0, 0.0]
    assert m["velocity_error_rms_mps"] == pytest.approx([0.0, 0.05, 0.0], abs=1e-4)
    assert m["attitude_error_rms_deg"] == pytest.approx([math.degrees(0.01), 0.0], abs=1e-3)
    for p in res.figures:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000
    assert json.loads(res.metrics_path.read_text())["flight"]["rmse_m"] == fl["rmse_m"]


def test_plot_time_from_the_start_disarmed_is_no_segment_internals(tmp_path) -> None:
    _write_flight(tmp_path / "g.telemetry.jsonl", t0=100.0, armed_from=2.0, lam=True)
    (tmp_path / "scenario.toml").write_text('[disturbance]\nmodel = "paper"\n')
    res = plot.plot_log(tmp_path / "g")
    m = res.metrics
    assert m["recording_t0_s"] == 100.0 and "from the local origin" in m["frame"]
    segs = m["segments"]
    assert [s["name"] for s in segs] == ["hold", "trajectory paper"]
    assert segs[0]["t0_s"] == pytest.approx(2.0) and segs[0]["duration_s"] == pytest.approx(2.0)
    assert m["flight"]["t0_s"] == pytest.approx(2.0)
    assert {p.name for p in res.figures} >= {"g_internals.png", "g_observer.png"}
    f = plot.load_flight(tmp_path / "g.telemetry.jsonl")
    assert f.aux["lambda1"].y[-1, 0] == pytest.approx(1.0) and "W1_norm" in f.nn
    assert f.att.y[0, 2] == pytest.approx(90.0)  # psi 0 (east) is heading 90


def test_a_hold_whose_setpoint_moves_is_a_goto() -> None:
    modes = ["AUTO.LOITER", "AUTO.TAKEOFF", "AUTO.LOITER", "AUTO.LOITER ", "AUTO.LAND"]
    f = plot.Flight(ref_source=list(zip([0.0, 2.0, 5.0, 8.0, 12.0], modes, strict=True)))
    f.ref_source[3] = (8.0, "AUTO.LOITER")  # two holds back to back (ids differ above)
    t = np.linspace(0, 14, 1401)
    y = np.zeros((1401, 3))
    y[t >= 5.0, 2] = 2.0  # 5..8 s: a hold re-referenced once as it begins: no goto
    y[t >= 8.0, 0] = np.clip((t[t >= 8.0] - 8.0), 0.0, 3.0)  # 8..12 s: 3 m north: a goto
    f.ref_pos = plot.Series(t, y)
    assert [n for n, *_ in plot.segments(f)] == ["hold", "takeoff", "hold", "goto", "land"]


def _tlog(path) -> None:
    """A foreign tlog (MAVProxy's format): the vehicle disarmed, armed in AUTO.TAKEOFF, then
    AUTO.LOITER, then disarmed; home 0.27 m north of the local origin."""
    from quadsil import px4modes

    f = open(path, "wb")  # noqa: SIM115
    mav = common.MAVLink(None, srcSystem=1, srcComponent=1)
    gcs = common.MAVLink(None, srcSystem=255, srcComponent=190)

    def put(msg, m=mav) -> None:
        f.write(struct.pack(">Q", 0) + msg.pack(m))

    put(gcs.heartbeat_encode(6, 8, 0, 0, 4), gcs)
    for k in range(200):  # 20 s at 10 Hz
        t = k / 10
        mode = "AUTO.TAKEOFF" if 3 <= t < 8 else "AUTO.LOITER"
        armed = 3 <= t < 15
        cm = px4modes.lookup(mode).custom_mode
        put(mav.heartbeat_encode(2, 12, 129 if armed else 1, cm, 4))
        up = min(2.0, max(0.0, t - 3))
        put(mav.local_position_ned_encode(int(5000 + t * 1000), 0.27, 0.0, -up, 0, 0, 0))
        put(mav.attitude_encode(int(5000 + t * 1000), 0.0, 0.0, math.radians(90), 0, 0, 0))
        if k == 0:
            put(mav.home_position_encode(0, 0, 0, 0.27, 0.0, 0.0, (1, 0, 0, 0), 0, 0, 0))
    f.close()


def test_plot_reads_a_foreign_tlog_alone(tmp_path) -> None:
    _tlog(tmp_path / "mav.tlog")
    res = plot.plot_log(tmp_path / "mav.tlog")
    m = res.metrics
    assert "from home" in m["frame"] and m["recording_t0_s"] == pytest.approx(5.0)
    assert [s["name"] for s in m["segments"]] == ["takeoff", "hold"]
    assert m["segments"][0]["t0_s"] == pytest.approx(3.0, abs=0.11)
    assert m["segments"][1]["duration_s"] == pytest.approx(7.0, abs=0.21)  # disarmed at 15 s
    f = plot_tlog.load_tlog(tmp_path / "mav.tlog")
    assert f.est.y[0] == pytest.approx([0.0, 0.0, 0.0])  # at home, not 0.27 m north of it
    assert f.est.y[-1, 2] == pytest.approx(2.0) and f.att.y[0, 2] == pytest.approx(90.0)
    assert any(p.name == "mav_tracking.png" for p in res.figures)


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
