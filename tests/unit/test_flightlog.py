"""The ULog writer (autopilot.ulog) and the flight log (autopilot.flightlog), read back by
pyulog, PX4's reference reader (what ulog_info, ulog2csv and Flight Review use)."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import pytest

from autopilot.control.params import ControlParams
from autopilot.flightlog import FlightLog
from autopilot.mavlink.params_server import ParamStore
from autopilot.params import AutopilotParams
from autopilot.types import ControlOutput, Reference, VehicleState
from autopilot.ulog import ULogWriter

pyulog = pytest.importorskip("pyulog")


def test_writer_bytes_read_back_by_pyulog(tmp_path) -> None:
    w = ULogWriter(start_us=1_000)
    t = w.format("pose", [("uint64_t", "timestamp"), ("float[3]", "p"), ("uint8_t", "ok")])
    raw = w.header() + w.info("sys_name", "quadsil") + w.info("time_ref_utc", 0, "int32_t")
    raw += w.definition(t) + w.param("MIS_TAKEOFF_ALT", 2.5, True) + w.param("GF_ACTION", 2, False)
    raw += w.subscribe(t)
    for k in range(5):
        raw += w.data(t, (1_000 + 10_000 * k, 1.0 * k, 2.0, -3.5, k % 2))
    raw += w.text(b"6", 41_000, "hello")
    path = tmp_path / "a.ulg"
    path.write_bytes(raw)
    u = pyulog.ULog(str(path))
    assert not u.file_corruption
    assert u.msg_info_dict["sys_name"] == "quadsil"
    assert u.initial_parameters == {"MIS_TAKEOFF_ALT": 2.5, "GF_ACTION": 2}
    d = u.get_dataset("pose").data
    assert list(d["timestamp"]) == [1_000, 11_000, 21_000, 31_000, 41_000]
    assert list(d["p[0]"]) == [0, 1, 2, 3, 4] and set(d["p[2]"]) == {-3.5}
    assert list(d["ok"]) == [0, 1, 0, 1, 0]
    assert u.logged_messages[0].message == "hello"
    # every prefix of a log is a log (what a resumed download relies on): no corruption
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(raw[: len(raw) - 20])
    assert len(pyulog.ULog(str(cut)).get_dataset("pose").data["timestamp"]) == 4


@dataclass
class FakeFlight:
    armed: bool = False


@dataclass
class FakeController:
    def update(self, t, state, ref, dt):
        return ControlOutput((7.8, 0, 0, 0), (7.8, 0, 0, 0), {"D_t_hat": (0.0, 0.0, 0.0)})


@dataclass
class FakeAp:
    """What FlightLog reads of an Autopilot: the snapshot, the last output, the counters."""

    t_s: float = 0.0
    flight: FakeFlight = field(default_factory=FakeFlight)
    controller: FakeController = field(default_factory=FakeController)
    controller_name: str = "ft"
    period_s: float = 0.002
    last_output: ControlOutput | None = None
    counters: SimpleNamespace = field(
        default_factory=lambda: SimpleNamespace(control_ticks=0, deadline_misses=0)
    )

    def time_boot_ms(self) -> int:
        return int(self.t_s * 1000.0)

    def snapshot(self):
        x = self.t_s
        st = VehicleState(position_m=(x, 0.0, 1.0), velocity_mps=(1.0, 0.0, 0.0))
        ref = Reference(position_m=(x, 0.0, 1.0)) if self.last_output is not None else None
        return SimpleNamespace(time_usec=round(self.t_s * 1e6), state=st, reference=ref,
                               estimate_ok=True, armed=self.flight.armed, mode="POSCTL",
                               landed_state=2)  # fmt: skip


def _fly(ap: FakeAp, log: FlightLog, seconds: float, armed: bool, outputs: bool) -> None:
    ap.flight.armed = armed
    for _ in range(round(seconds / ap.period_s)):
        ap.t_s += ap.period_s
        ap.counters.control_ticks += 1
        if outputs:
            u = (7.8, 0.01, -0.02, 0.0)
            ap.last_output = ControlOutput(u, u, {"D_t_hat": (0.1, 0.2, 0.3), "W_norm": 1.5})
        log.on_tick(ap)


def test_one_log_per_armed_flight_fields_and_timestamps(tmp_path) -> None:
    store = ParamStore(AutopilotParams(), ControlParams())
    log = FlightLog(tmp_path / "log", rate_hz=50.0, params=store)
    ap = FakeAp()
    _fly(ap, log, 1.0, armed=False, outputs=False)  # nothing logged on the ground, disarmed
    assert log.current is None and not (tmp_path / "log").exists()
    _fly(ap, log, 0.5, armed=True, outputs=False)  # armed, motors idle: internals probed
    path = log.current
    assert path is not None and path.parent.parent == tmp_path / "log"
    _fly(ap, log, 2.0, armed=True, outputs=True)
    _fly(ap, log, 0.1, armed=False, outputs=True)  # disarm closes
    assert log.current is None and log.closed == [path]
    _fly(ap, log, 0.2, armed=True, outputs=True)  # a second flight, a second file
    log.close(wait_s=5.0)
    assert len(log.closed) == 2 and log.closed[1] != path
    _wait_written(log.closed)

    u = pyulog.ULog(str(path))
    assert not u.file_corruption and u.msg_info_dict["sys_name"] == "quadsil"
    assert u.initial_parameters["MIS_TAKEOFF_ALT"] == pytest.approx(2.5)
    names = {d.name for d in u.data_list}
    assert {"vehicle_state", "reference", "actuator_inputs", "controller_internals",
            "vehicle_status", "timing"} <= names  # fmt: skip
    vs = u.get_dataset("vehicle_state").data
    ts = vs["timestamp"]
    # 50 Hz of autopilot time from arming (t = 1.002 s) to the disarm sample
    assert ts[0] == 1_002_000 and all(b - a == 20_000 for a, b in itertools.pairwise(ts[:-1]))
    assert 2.5 * 50 - 2 <= len(ts) <= 2.6 * 50 + 2
    assert vs["position_enu_m[0]"][0] == pytest.approx(1.002) and set(vs["position_enu_m[2]"]) == {
        1
    }
    ai = u.get_dataset("actuator_inputs").data
    assert ai["motors_on"][0] == 0 and ai["motors_on"][-1] == 1
    assert ai["u_commanded[0]"][-1] == pytest.approx(7.8) and ai["u_applied[2]"][
        -1
    ] == pytest.approx(-0.02)
    ci = u.get_dataset("controller_internals").data
    # declared from the probe (D_t_hat only); a signal not declared is not logged
    assert ci["D_t_hat[1]"][-1] == pytest.approx(0.2) and "W_norm" not in ci
    ref = u.get_dataset("reference").data
    assert (
        ref["valid"][0] == 0 and math.isnan(ref["position_enu_m[0]"][0]) and ref["valid"][-1] == 1
    )


def _wait_written(paths: list[Path]) -> None:
    for p in paths:
        assert p.exists() and p.stat().st_size > 1000


def test_disk_error_stops_logging_not_the_flight(tmp_path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    log = FlightLog(blocker, rate_hz=50.0)
    ap = FakeAp()
    _fly(ap, log, 1.5, armed=True, outputs=True)  # no exception out of on_tick
    log.close(wait_s=5.0)
    assert log.error is not None and str(blocker) in log.error  # reported, never raised
    _fly(ap, log, 0.5, armed=True, outputs=True)  # and no new log after that
    assert log.current is None


def test_log_dir_and_rate_are_checked_at_start(tmp_path) -> None:
    from autopilot.cli import _log_dir_problem

    assert _log_dir_problem(None, 0.0) is None  # no flight log: nothing to check
    assert _log_dir_problem(tmp_path / "new" / "logs", 100.0) is None
    assert (tmp_path / "new" / "logs").is_dir()  # made, as PX4 makes its log folder
    (tmp_path / "f").write_text("x")
    assert "not a folder" in _log_dir_problem(tmp_path / "f", 100.0)
    for bad in (0.0, float("nan"), 5000.0):
        assert "--log-rate" in _log_dir_problem(tmp_path, bad)


def test_two_flights_in_one_second_get_two_files(tmp_path) -> None:
    # the writer thread creates a file later than the name is chosen: a name handed out but
    # not yet on disk is taken too (lockstep flies two flights within one wall second)
    from datetime import UTC, datetime

    from autopilot.flightlog import log_path

    when = datetime(2026, 12, 21, 18, 16, 19, tzinfo=UTC)
    first = log_path(tmp_path, when)
    second = log_path(tmp_path, when, taken=[first])
    assert first.name == "18_16_19.ulg" and second.name == "18_16_19_1.ulg"
