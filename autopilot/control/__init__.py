"""Control laws: the paper finite-time controller, PID and SMC baselines.

`make_controller("ft" | "pid" | "smc", params_path=None)` builds one; gains.toml holds the
defaults (the paper's table for "ft").
"""

from autopilot.control.registry import CONTROLLER_NAMES, make_controller

__all__ = ["CONTROLLER_NAMES", "make_controller"]
