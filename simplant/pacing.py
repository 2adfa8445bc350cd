"""Lockstep pacing: hold simulated time to F x wall time (PX4_SIM_SPEED_FACTOR).

In lockstep the plant steps as soon as the autopilot answers, so the simulation runs as fast
as the two processes can (7x real time idle on this machine). `Pacer` holds it back: after
each step it sleeps until wall time has caught up with `sim_s / F` (from the first paced
step on), so an interactive flight at F = 1 runs as a real one would. F = inf ("max") never
sleeps: tests, experiments and benchmarks.

The schedule is absolute (no drift from sleep overshoot); when the stack cannot keep up
(slower than F) it runs as fast as it can, and after a stall longer than `max_lag_s` (an
autopilot restarting, the lockstep timeout re-sending) the schedule restarts from now
rather than racing to catch up. Simulated time is in seconds of the plant's clock, wall time
in seconds of `clock` (time.monotonic).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass

ENV = "PX4_SIM_SPEED_FACTOR"  # PX4 SITL's variable, the default of --speed-factor
MAX = "max"


def parse_speed_factor(text: str | float) -> float:
    """'max' (or 'inf') -> inf, else a finite number > 0; ValueError with the reason."""
    s = str(text).strip().lower()
    if s in (MAX, "inf"):
        return math.inf
    try:
        f = float(s)
    except ValueError:
        raise ValueError(f"speed factor must be a number > 0 or 'max', got {text!r}") from None
    if not (math.isfinite(f) and f > 0.0):
        raise ValueError(f"speed factor must be a number > 0 or 'max', got {text!r}")
    return f


def default_speed_factor(environ: dict[str, str] | None = None) -> str:
    """$PX4_SIM_SPEED_FACTOR if set (as PX4 SITL reads it), else 1 (real time)."""
    env = os.environ if environ is None else environ
    return env.get(ENV, "").strip() or "1"


@dataclass
class Pacer:
    """Call `pace(sim_s)` after each lockstep step; it sleeps so that sim time runs at
    `speed_factor` x wall time. Counts the time slept and the schedule restarts."""

    speed_factor: float
    max_lag_s: float = 0.25
    clock: Callable[[], float] = time.monotonic
    sleep: Callable[[float], None] = time.sleep
    slept_s: float = 0.0
    restarts: int = 0
    _wall0: float | None = None
    _sim0: float = 0.0

    @property
    def paced(self) -> bool:
        return math.isfinite(self.speed_factor)

    def pace(self, sim_s: float) -> float:
        """Hold until wall time reaches the schedule for sim_s; how late (s, >= 0) the step
        came relative to it (0 when it had to wait)."""
        if not self.paced:
            return 0.0
        now = self.clock()
        if self._wall0 is None:
            self._wall0, self._sim0 = now, sim_s
            return 0.0
        due = self._wall0 + (sim_s - self._sim0) / self.speed_factor
        if due > now:
            self.sleep(due - now)
            self.slept_s += due - now
            return 0.0
        late = now - due
        if late > self.max_lag_s:  # a stall: restart the schedule here, do not race after it
            self._wall0, self._sim0 = now, sim_s
            self.restarts += 1
        return late
