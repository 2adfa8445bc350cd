"""`gs` / `groundstation`: the operator's command line.

Every command that talks to the vehicle waits for its acknowledgement and exits with 0 when
accepted, 1 when rejected or when nothing answered within --timeout, 2 on a usage error.

One module per kind of command; each registers its commands on `app` (or a group of it) from
groundstation/cli/app.py, which also holds the global options and the link/exit-code helpers:
- vehicle.py: status, arm, disarm, takeoff, land, hold, mode, goto
- flight.py: offboard, trajectory, formation
- mission.py, param.py, log.py: the `gs mission ...`, `gs param ...` and `gs log ...` groups
- views.py: record, watch, plot
- stack.py: sitl, demo, bench
A new command: a new module here (`from groundstation.cli.app import app`, then
`@app.command()`) and its name in COMMAND_MODULES; `gs --help` lists the commands in that order.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

import importlib

from groundstation.cli.app import app

COMMAND_MODULES = ("vehicle", "flight", "mission", "param", "log", "views", "stack")  # help order
for _name in COMMAND_MODULES:
    importlib.import_module(f"groundstation.cli.{_name}")

__all__ = ["app", "main"]


def main() -> None:
    app()


if __name__ == "__main__":
    main()
