"""`make_controller(name, params_path)`: the one way to build a controller by name."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from autopilot.control.base import Controller
from autopilot.control.params import ControlParams, load_params

CONTROLLER_NAMES = ("ft", "pid", "smc", "ft_tuned")


def make_controller(
    name: str, params_path: str | Path | None = None, params: ControlParams | None = None
) -> Controller:
    """ "ft" (the paper's finite-time controller, the paper's gains [ft]), "ft_tuned" (the same
    law, gains [ft_tuned]), "pid" or "smc", with the gains of
    `params_path` (default: the shipped gains.toml) or an already built `params`."""
    from autopilot.control.finite_time import FiniteTimeController
    from autopilot.control.pid import PIDController
    from autopilot.control.smc import SMCController

    classes = {"ft": FiniteTimeController, "pid": PIDController, "smc": SMCController}
    if name not in CONTROLLER_NAMES:
        raise ValueError(f"unknown controller {name!r} (known: {', '.join(CONTROLLER_NAMES)})")
    p = params if params is not None else load_params(params_path)
    if name == "ft_tuned":  # the paper's law with the [ft_tuned] gains
        ctrl = FiniteTimeController(dataclasses.replace(p, ft=p.ft_tuned))
        ctrl.name = "ft_tuned"
        return ctrl
    return classes[name](p)
