"""ParamStore and the parameter table: names, mapping, validation, in-flight flag, files."""

from __future__ import annotations

import math
import struct
from pathlib import Path

import pytest

from autopilot.control.params import ControlParams
from autopilot.control.params import load_params as load_control
from autopilot.mavlink import param_table as pt
from autopilot.mavlink.params_server import ParamStore
from autopilot.params import AutopilotParams, load_params


@pytest.fixture
def store() -> ParamStore:
    return ParamStore(load_params(None), load_control())


def test_names_unique_and_at_most_16_chars(store):
    names = store.names()
    assert len(names) == len(set(names)) > 100
    assert max(len(n) for n in names) == 16  # MPC_Z_VEL_MAX_UP, QS_MIS_MAX_ITEMS use them all
    assert all(n.isupper() or "_" in n for n in names)


@pytest.mark.parametrize(
    ("name", "key"),
    [
        ("MIS_TAKEOFF_ALT", "autopilot.flight.takeoff_alt_m"),
        ("MPC_XY_VEL_MAX", "autopilot.flight.max_speed_xy_mps"),
        ("MPC_Z_VEL_MAX_UP", "autopilot.flight.max_speed_up_mps"),
        ("MPC_Z_VEL_MAX_DN", "autopilot.flight.max_speed_down_mps"),
        ("MPC_LAND_SPEED", "autopilot.flight.land_speed_mps"),
        ("COM_OF_LOSS_T", "autopilot.failsafe.offboard_loss_timeout_s"),
        ("COM_DL_LOSS_T", "autopilot.failsafe.gcs_loss_timeout_s"),
        ("GF_MAX_HOR_DIST", "autopilot.geofence.max_hor_dist_m"),
        ("FT_K1_X", "control.ft.k1[0]"),
        ("FT_K2_Z", "control.ft.k2[2]"),
        ("FT_M1_R", "control.ft.m1[0]"),
        ("FT_VA", "control.ft.Va"),
        ("FT_L1_Y", "control.ft.L1[1]"),
        ("PID_ATT_KD_Y", "control.pid.attitude.kd[2]"),
        ("SMC_POS_KSW_Z", "control.smc.position.k_sw[2]"),
        ("QS_CTRL", "autopilot.controller.name"),
        ("QS_EST", "autopilot.estimator.name"),
    ],
)
def test_px4_and_controller_names_map_to_their_fields(store, name, key):
    assert store.definition(name).key == key


def test_get_reads_the_dataclasses_and_defaults_match(store):
    for d in store.table:
        assert store.get(d.name) == d.default, d.name
    assert store.get("FT_K1_Y") == ControlParams().ft.k1[1] == 3.0
    assert store.get("QS_CTRL") == 0.0  # "ft"
    assert store.definition("QS_CTRL").choices == ("ft", "pid", "smc", "ft_tuned")


def test_set_changes_only_its_field_and_notifies(store):
    seen = []
    store.on_change(lambda a, c, n: seen.append((n, c.ft.k1, a.flight.takeoff_alt_m)))
    before = store.control
    assert store.set("FT_K1_Y", 4.5) == (True, "")
    assert store.control.ft.k1 == (2.0, 4.5, 1.3)
    assert store.control.ft.k2 == before.ft.k2 and store.control.pid == before.pid
    assert store.set("MIS_TAKEOFF_ALT", 5.0) == (True, "")
    assert seen == [("FT_K1_Y", (2.0, 4.5, 1.3), 2.5), ("MIS_TAKEOFF_ALT", (2.0, 4.5, 1.3), 5.0)]
    assert store.set("MIS_TAKEOFF_ALT", 5.0) == (True, "")  # unchanged: no callback
    assert len(seen) == 2


@pytest.mark.parametrize(
    ("name", "value", "why"),
    [
        ("FT_K1_X", -1.0, "must be > 0"),
        ("FT_K1_X", 0.0, "must be > 0"),
        ("FT_K1_X", math.nan, "finite"),
        ("FT_K1_X", math.inf, "finite"),
        ("MIS_TAKEOFF_ALT", 1000.0, "must be <= 100"),
        ("FT_VA", 1.5, "must be <= 1"),
        ("QS_CTRL", 4, "0..3"),
        ("QS_CTRL", 1.5, "integer"),
        ("FT_ABL_NET", 2, "0 or 1"),
        ("NAV_DLL_ACT", 4, "not one of"),
        ("QS_U1_MIN", 9.5, "thrust_max_n must exceed"),  # the dataclass' own validate()
        ("NO_SUCH_PARAM", 1.0, "unknown"),
    ],
)
def test_refused_sets_leave_the_old_value_and_say_why(store, name, value, why):
    old_a, old_c = store.autopilot, store.control
    ok, reason = store.set(name, value)
    assert not ok and why in reason and reason.startswith(name if "NO_" not in name else "unknown")
    assert store.autopilot is old_a and store.control is old_c


def test_enum_and_bool_sets(store):
    assert store.set("QS_CTRL", 2) == (True, "")
    assert store.autopilot.controller.name == "smc"
    assert store.set("FT_ABL_OBS", 0) == (True, "")
    assert store.control.ft.ablation.observers is False
    assert store.set("FT_RBF_N", 9) == (True, "")
    assert store.control.ft.rbf.n_nodes == 9 and isinstance(store.control.ft.rbf.n_nodes, int)


def test_in_flight_flag(store):
    assert not store.definition("QS_CTRL").in_flight
    assert not store.definition("QS_EST").in_flight
    assert store.definition("FT_K1_X").in_flight and store.definition("COM_OF_LOSS_T").in_flight
    ok, why = store.set("QS_CTRL", 1, flying=True)
    assert not ok and "in flight" in why and store.autopilot.controller.name == "ft"
    assert store.set("QS_CTRL", 0, flying=True) == (True, "")  # same value: harmless
    assert store.set("FT_K1_X", 2.2, flying=True) == (True, "")


def test_save_load_round_trip(store, tmp_path: Path):
    store.set("FT_K2_Z", 4.25)
    store.set("QS_CTRL", 1)
    store.set("MIS_TAKEOFF_ALT", 3.5)
    f = tmp_path / "p.toml"
    store.save(f)
    fresh = ParamStore(AutopilotParams(), ControlParams())
    assert fresh.load(f) == []
    assert fresh.autopilot == store.autopilot and fresh.control == store.control


def test_load_reports_bad_entries_and_applies_the_rest(store, tmp_path: Path):
    f = tmp_path / "p.toml"
    f.write_text('FT_K1_X = -3\nNOPE = 1\nMIS_TAKEOFF_ALT = 4.0\nQS_CTRL = "pid"\n')
    problems = store.load(f)
    assert len(problems) == 3 and all(p.startswith(str(f)) for p in problems)
    assert store.get("MIS_TAKEOFF_ALT") == 4.0 and store.get("FT_K1_X") == 2.0


def test_bytewise_int32_encoding_and_tolerant_decode(store):
    d = store.definition("QS_CTRL")
    assert d.mav_type == pt.MAV_PARAM_TYPE_INT32
    wire = pt.encode_value(d, 2)
    assert struct.pack("<f", wire) == struct.pack("<i", 2)
    assert pt.decode_value(d, wire, pt.MAV_PARAM_TYPE_INT32) == 2.0
    assert pt.decode_value(d, 2.0, pt.MAV_PARAM_TYPE_INT32) == 2.0  # a client that casts
    assert pt.decode_value(d, 0.0, pt.MAV_PARAM_TYPE_INT32) == 0.0
    f = store.definition("FT_K1_X")
    assert f.mav_type == pt.MAV_PARAM_TYPE_REAL32
    f32 = struct.unpack("<f", struct.pack("<f", 0.1))[0]
    assert pt.decode_value(f, f32, pt.MAV_PARAM_TYPE_REAL32) == 0.1  # shortest decimal


def test_docs_parameter_table_is_the_generated_one():
    docs = Path(__file__).resolve().parents[2] / "docs" / "parameters.md"
    assert pt.markdown_table() in docs.read_text()
