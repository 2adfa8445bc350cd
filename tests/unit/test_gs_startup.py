"""gs starts cheaply: every test and every operator pays its start-up on each command.

Measured (2 cores): 1.17 CPU s per `gs status` before, 0.62 s after loading mavutil's
mavexpression lazily (it pulls in numpy) and not loading pymavlink's "all" dialect.
"""

from __future__ import annotations

import os
import subprocess
import sys

PROBE = (
    "import sys, groundstation.cli\n"
    "from pymavlink import mavutil\n"
    "heavy = [m for m in ('numpy', 'pymavlink.dialects.v10.all',"
    " 'matplotlib', 'zenoh') if type(sys.modules.get(m)).__name__ == 'module']\n"  # not lazy
    "print(','.join(heavy))\n"
    "print(mavutil.mavlink.__name__)\n"
)


def test_the_cli_imports_neither_numpy_nor_the_mavlink1_all_dialect() -> None:
    env = {k: v for k, v in os.environ.items() if k != "MAVLINK_DIALECT"}
    r = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True,
                       timeout=60, env=env)  # fmt: skip
    assert r.returncode == 0, r.stderr
    heavy, _dialect = r.stdout.splitlines()
    assert heavy == "", f"gs start-up imports {heavy}"


def test_the_lazy_mavexpression_still_works() -> None:
    code = (
        "import groundstation\nfrom pymavlink import mavexpression\n"
        "print(mavexpression.evaluate_expression('2*3', {}))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == "6", r.stdout + r.stderr
