"""docs/wire-contract.md says what quadsil/wire.py and simplant/hil/ do: same numbers."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from quadsil import wire
from simplant import hil

DOC = Path(__file__).resolve().parents[2] / "docs" / "wire-contract.md"
TEXT = DOC.read_text()
MODULES = {"wire": wire, "hil": hil}

ROW = re.compile(r"^\| `((?:wire|hil)\.[A-Za-z_.]+)` \| ([^|]+?) \|", re.M)
ROWS = ROW.findall(TEXT)


def resolve(path: str):
    mod, *names = path.split(".")
    obj = MODULES[mod]
    for i, name in enumerate(names):
        if dataclasses.is_dataclass(obj) and i == len(names) - 1:
            return {f.name: f.default for f in dataclasses.fields(obj)}[name]
        obj = getattr(obj, name)
    return obj


def parse_value(text: str):
    text = text.strip()
    for conv in (lambda s: int(s, 0), float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


def test_the_constants_table_exists_and_is_not_trivial():
    assert len(ROWS) >= 20


@pytest.mark.parametrize(("path", "value"), ROWS, ids=[r[0] for r in ROWS])
def test_each_documented_constant_matches_the_code(path, value):
    actual = resolve(path)
    doc = parse_value(value)
    assert doc == actual


def test_every_wire_constant_is_documented():
    skip = {"ZENOH_PREFIX", "TELEMETRY_TOPICS"}  # the zenoh section documents these
    names = {
        n
        for n, v in vars(wire).items()
        if n.isupper() and not n.startswith("DEFAULT_") and n not in skip
        if isinstance(v, int | float | str)
    }
    documented = {p.split(".", 1)[1] for p, _ in ROWS if p.startswith("wire.")}
    assert names <= documented, f"undocumented: {sorted(names - documented)}"


def test_default_links_are_the_documented_port():
    assert f"`udpin:127.0.0.1:{wire.PLANT_PORT}`" in TEXT
    assert f"udpin:127.0.0.1:{wire.PLANT_PORT}" == wire.DEFAULT_PLANT_LISTEN


def test_documented_message_ids_are_mavlinks():
    found = re.findall(r"^### ([A-Z_]+) \(id (\d+)\)", TEXT, re.M)
    assert {n for n, _ in found} >= {
        "HIL_SENSOR",
        "HIL_GPS",
        "HIL_STATE_QUATERNION",
        "ODOMETRY",
        "HIL_ACTUATOR_CONTROLS",
    }
    for name, msgid in found:
        assert int(msgid) == getattr(mavlink, f"MAVLINK_MSG_ID_{name}")


def test_documented_fields_exist_in_the_messages():
    """Every field named in a message's table is a field of that message."""
    sections = re.split(r"^### ", TEXT, flags=re.M)
    checked = 0
    for sec in sections:
        m = re.match(r"([A-Z_]+) \(id \d+\)", sec)
        if not m:
            continue
        cls = mavlink.mavlink_map[getattr(mavlink, f"MAVLINK_MSG_ID_{m.group(1)}")]
        for cell in re.findall(r"^\| `([^`]+)`", sec, re.M):
            for name in re.split(r",\s*", cell):
                base = re.sub(r"\[.*\]$", "", name)
                assert base in cls.fieldnames, f"{m.group(1)}.{base}"
                checked += 1
    assert checked >= 40


@pytest.mark.parametrize("u", [(4.5, 2.0, -3.0, 1.0), (8.0, -1.0, 0.5, -7.0)])
def test_documented_actuator_mapping_is_the_code(u):
    """Evaluate the doc's `controls[i]` formulas and compare with controls_from_inputs."""
    rows = re.findall(r"^\| `controls\[(\d)\]` \| (?:[^`|]*?)`([^`]+)`", TEXT, re.M)
    assert [int(i) for i, _ in rows] == [0, 1, 2, 3]
    env = {"u1": u[0], "u2": u[1], "u3": u[2], "u4": u[3]}
    got = [eval(expr, {}, env) for _, expr in rows]  # formulas like "-u3 / 8"
    assert got == pytest.approx(wire.controls_from_inputs(u)[:4])
    back, _ = wire.inputs_from_controls(wire.controls_from_inputs(u))
    assert back == pytest.approx(u)
