"""docs/failsafes.md's table names every failsafe parameter with the default the code has."""

from __future__ import annotations

import re
from pathlib import Path

from autopilot.mavlink.param_table import TABLE

DOC = Path(__file__).resolve().parents[2] / "docs" / "failsafes.md"
FAILSAFE_ROOTS = ("failsafe", "geofence")
FAILSAFE_PATHS = {("loop", "sensor_timeout_s")}


def table_rows() -> list[list[str]]:
    lines = [ln for ln in DOC.read_text().splitlines() if ln.startswith("| ")]
    head = next(i for i, ln in enumerate(lines) if ln.startswith("| trigger |"))
    rows = []
    for ln in lines[head + 1 :]:
        cells = [c.strip() for c in ln.strip("|").split("|")]
        if len(cells) != 5:
            break
        rows.append(cells)
    return rows


def documented_defaults() -> dict[str, float]:
    """`NAME` (default ...) in the parameters column -> default."""
    out: dict[str, float] = {}
    for row in table_rows():
        for name, value in re.findall(r"`([A-Z][A-Z0-9_]+)` \((-?[\d.]+)", row[4]):
            out[name] = float(value)
    return out


def test_every_failsafe_parameter_is_in_the_table_with_its_default() -> None:
    by_name = {d.name: d for d in TABLE}
    doc = documented_defaults()
    assert len(table_rows()) >= 8
    for name, value in doc.items():
        assert name in by_name, f"{name}: not a parameter"
        assert by_name[name].default == value, (name, by_name[name].default, value)
    failsafe = {
        d.name for d in TABLE if d.path[0] in FAILSAFE_ROOTS or tuple(d.path) in FAILSAFE_PATHS
    }
    assert failsafe - set(doc) == set(), "failsafe parameters missing from docs/failsafes.md"
