"""The three programs never import one another, read from their source (every import
statement, also those inside functions): simplant, autopilot and groundstation may use
quadsil and third-party packages only. (groundstation's loaded modules are also checked at run
time in tests/unit/test_gs_bench.py.)"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PROGRAMS = ("simplant", "autopilot", "groundstation")
FORBIDDEN = {*PROGRAMS, "experiments", "bench", "tests"}


def imported_roots(package: Path) -> dict[str, set[str]]:
    """{top-level module imported: {files importing it}} for every .py under `package`."""
    out: dict[str, set[str]] = {}
    for path in package.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                roots = [a.name.split(".")[0] for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                roots = [node.module.split(".")[0]]
            else:
                continue
            for r in roots:
                out.setdefault(r, set()).add(path.relative_to(package).as_posix())
    return out


@pytest.mark.parametrize("program", PROGRAMS)
def test_a_program_imports_no_other_program(program):
    roots = imported_roots(REPO / program)
    bad = {r: sorted(files) for r, files in roots.items() if r in FORBIDDEN - {program}}
    assert not bad, f"{program} imports {bad}"


def test_the_scan_sees_imports_inside_functions(tmp_path):
    (tmp_path / "m.py").write_text("def f():\n    from simplant import model\n    import os\n")
    assert imported_roots(tmp_path) == {"simplant": {"m.py"}, "os": {"m.py"}}
