"""The README's Python example runs and tracks the paper's reference."""

from __future__ import annotations

import math
import re
from pathlib import Path


def test_readme_python_example_runs() -> None:
    text = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)  # type: ignore[union-attr]
    ns: dict = {"print": lambda *a: None}
    exec(compile(code, "README.md", "exec"), ns)  # our own documentation
    p = ns["plant"].state.position_m
    t = 20_000 * 0.001
    ref = (math.sin(t), math.cos(t), -0.3 * t)
    assert math.dist(p, ref) < 0.02  # the paper's accuracy, as make paper reports
