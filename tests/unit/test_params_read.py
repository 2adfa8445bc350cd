"""Every parameter of the MAVLink table is read by some code: a documented parameter that
nothing reads does nothing (COM_OBL_RC_ACT and NAV_ACC_RAD once did exactly that).

The scan: every attribute read (`x.field`) in the autopilot's source, outside the modules
that only define, load or serve parameters; each table entry's field name must be among them.
"""

from __future__ import annotations

import ast
from pathlib import Path

from autopilot.mavlink.param_table import TABLE

ROOT = Path(__file__).resolve().parents[2] / "autopilot"
# Modules that define, load, list or serve parameters generically: reading a field there
# (or by getattr) says nothing about whether the parameter does anything.
NOT_USES = {
    "params.py",
    "control/params.py",
    "estimation/params.py",
    "mavlink/param_table.py",
    "mavlink/params_server.py",
}


def attribute_reads(root: Path) -> set[str]:
    names: set[str] = set()
    for path in root.rglob("*.py"):
        if path.relative_to(root).as_posix() in NOT_USES:
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Load):
                names.add(node.attr)
    return names


def test_every_table_parameter_is_read_somewhere():
    reads = attribute_reads(ROOT)
    unread = sorted(f"{d.name} ({d.key})" for d in TABLE if d.path[-1] not in reads)
    assert not unread, f"parameters no code reads: {unread}"


def test_the_scan_finds_an_unread_field(tmp_path):
    # The scan itself: a field only defined is not a read; one read through an alias is.
    (tmp_path / "a.py").write_text("class P:\n    unused_m = 1.0\n    used_m = 2.0\n")
    (tmp_path / "b.py").write_text("def f(p):\n    q = p.mission\n    return q.used_m\n")
    reads = attribute_reads(tmp_path)
    assert "used_m" in reads and "mission" in reads and "unused_m" not in reads
