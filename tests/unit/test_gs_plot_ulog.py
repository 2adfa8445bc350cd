"""`gs plot` of an onboard ULog (groundstation.plot_ulog): PX4's topics (a small log written
with the autopilot's ULog writer in PX4's layout) and quadsil's own flight log."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.ulog import ULogWriter
from groundstation import plot, plot_ulog, userframe
from groundstation.link import UsageError
from quadsil import frames

pytest.importorskip("pyulog")

HOME_NED = (0.5, -0.2, 0.1)  # PX4's home is not its local origin


def _px4_ulog(path) -> None:
    """10 s at 10 Hz as PX4 logs them: take-off from home to 3 m facing east (AUTO.TAKEOFF,
    nav_state 17), then AUTO.LOITER (4); armed from t = 1 s."""
    w = ULogWriter(start_us=0)
    lp = w.format("vehicle_local_position", [("uint64_t", "timestamp"), ("float", "x"),
                                             ("float", "y"), ("float", "z")])  # fmt: skip
    sp = w.format("trajectory_setpoint", [("uint64_t", "timestamp"), ("float[3]", "position"),
                                          ("float", "yaw")])  # fmt: skip
    att = w.format("vehicle_attitude", [("uint64_t", "timestamp"), ("float[4]", "q")])
    hp = w.format("home_position", [("uint64_t", "timestamp"), ("float", "x"), ("float", "y"),
                                    ("float", "z"), ("bool", "valid_lpos")])  # fmt: skip
    vs = w.format("vehicle_status", [("uint64_t", "timestamp"), ("uint8_t", "arming_state"),
                                     ("uint8_t", "nav_state")])  # fmt: skip
    topics = (lp, sp, att, hp, vs)
    raw = w.header() + b"".join(w.definition(t) for t in topics)
    raw += b"".join(w.subscribe(t) for t in topics)
    q = frames.euler_to_quat(0.0, 0.0, math.pi / 2)  # heading 90: east
    for k in range(100):
        us, t = 10_000 + 100_000 * k, 0.01 + 0.1 * k
        up = min(3.0, max(0.0, t - 2.0))
        raw += w.data(lp, (us, HOME_NED[0], HOME_NED[1] + 0.01, HOME_NED[2] - up))
        raw += w.data(sp, (us, HOME_NED[0], HOME_NED[1], HOME_NED[2] - 3.0, math.pi / 2))
        raw += w.data(att, (us, *q))
        if k % 10 == 0:
            raw += w.data(hp, (us, *HOME_NED, True))
            raw += w.data(vs, (us, 2 if t >= 1.0 else 1, 17 if t < 6.0 else 4))
    path.write_bytes(raw)


def test_px4_ulog_in_the_operators_frame(tmp_path) -> None:
    _px4_ulog(tmp_path / "px4.ulg")
    f = plot_ulog.load_ulog(tmp_path / "px4.ulg")
    assert f.frame == userframe.FROM_HOME
    assert f.est.y[0] == pytest.approx((0.0, 0.01, 0.0), abs=1e-6)  # from home, not the origin
    assert f.est.y[-1] == pytest.approx((0.0, 0.01, 3.0), abs=1e-5)
    assert f.ref_pos.y[0] == pytest.approx((0.0, 0.0, 3.0), abs=1e-5)
    assert f.att.y[0] == pytest.approx((0.0, 0.0, 90.0), abs=1e-3)  # roll, pitch, heading
    assert f.ref_heading.y[0, 0] == pytest.approx(90.0, abs=1e-3)
    assert [m for _, m in f.ref_source] == ["AUTO.TAKEOFF", "AUTO.LOITER"]
    assert [a for _, a in f.armed] == [False, True]
    assert f.t0_s == pytest.approx(0.01) and f.est.t[0] == pytest.approx(0.0)
    res = plot.plot_log(tmp_path / "px4.ulg")
    names = {p.name for p in res.figures}
    assert {"px4_tracking.png", "px4_attitude.png", "px4_path3d.png"} <= names
    segs = [s["name"] for s in res.metrics["segments"]]
    assert "takeoff" in segs and "hold" in segs, res.metrics
    # the hold at 3 m is tracked to the 1 cm east offset
    hold = next(s for s in res.metrics["segments"] if s["name"] == "hold")
    assert hold["rms_norm_m"] == pytest.approx(0.01, abs=2e-3)


def test_quadsil_flight_log(tmp_path) -> None:
    """The autopilot's own ULog (FlightLog): ENU from the local origin as N E U (it logs no
    home: the frame says so), the inputs figure from actuator_inputs, the armed span."""
    from autopilot.control.params import ControlParams
    from autopilot.flightlog import FlightLog
    from autopilot.mavlink.params_server import ParamStore
    from autopilot.params import AutopilotParams
    from tests.support.procs import wait_for
    from tests.unit.test_flightlog import FakeAp, _fly

    log = FlightLog(tmp_path / "log", rate_hz=50.0,
                    params=ParamStore(AutopilotParams(), ControlParams()))  # fmt: skip
    ap = FakeAp()
    _fly(ap, log, 1.0, armed=True, outputs=True)
    _fly(ap, log, 0.1, armed=False, outputs=True)  # the disarm closes it (its thread writes)
    path = log.closed[0]

    def disarm_written() -> bool:  # the last sample, written by the log's thread
        try:
            f = plot_ulog.load_ulog(path)
        except UsageError:  # not there yet, or only its header
            return False
        return bool(f.armed) and f.armed[-1][1] is False

    wait_for(disarm_written, 10, "the log written up to the disarm", poll=0.1)
    f = plot_ulog.load_ulog(path)
    assert f.frame == userframe.FROM_ORIGIN and "vehicle_state" in f.pos_source
    # FakeAp flies east along x_ENU = t at 1 m: N 0, E t, U 1
    assert f.est.y[0] == pytest.approx((0.0, ap.period_s, 1.0), abs=1e-6)
    assert np.all(np.isfinite(f.ref_pos.y[-1])) and f.u_app.y[-1][0] == pytest.approx(7.8)
    assert [m for _, m in f.ref_source] == ["POSCTL"] and [a for _, a in f.armed] == [True, False]
    m = plot.compute_metrics(f)  # (the figures: the PX4 test draws them)
    assert m["segments"] and m["segments"][0]["rms_norm_m"] == pytest.approx(0.0, abs=1e-6)


def test_unreadable_or_foreign_ulog_is_a_usage_error(tmp_path) -> None:
    bad = tmp_path / "bad.ulg"
    bad.write_bytes(b"not a ulog at all")
    with pytest.raises(UsageError, match="not a readable ULog"):
        plot.plot_log(bad)
    w = ULogWriter(start_us=0)
    t = w.format("sensor_baro", [("uint64_t", "timestamp"), ("float", "pressure")])
    other = tmp_path / "other.ulg"
    other.write_bytes(w.header() + w.definition(t) + w.subscribe(t) + w.data(t, (1, 1e5)))
    with pytest.raises(UsageError, match="no vehicle_local_position"):
        plot.plot_log(other)
    with pytest.raises(UsageError, match="no such ULog"):
        plot.plot_log(tmp_path / "missing.ulg")
