"""Health bookkeeping shared by the estimators: innovation gates, counters, reasons."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(slots=True)
class Gate:
    """Innovation gate of one measurement kind (PX4 test ratio: y^2 / (gate^2 S) <= 1).

    `failing_since_usec` is the time of the first rejection after the last acceptance, so
    "persistently beyond the gate" is `time - failing_since_usec > gate_fail_s`.
    """

    sigma: float
    test_ratio: float = 0.0
    accepted: int = 0
    rejected: int = 0
    failing_since_usec: int = -1

    def check(self, ratio: float, time_usec: int) -> bool:
        """Record one measurement's test ratio; True when it may be fused."""
        self.test_ratio = ratio
        if ratio <= 1.0:
            self.accepted += 1
            self.failing_since_usec = -1
            return True
        self.rejected += 1
        if self.failing_since_usec < 0:
            self.failing_since_usec = time_usec
        return False

    def failing_for_s(self, time_usec: int) -> float:
        return 0.0 if self.failing_since_usec < 0 else (time_usec - self.failing_since_usec) * 1e-6

    def clear(self) -> None:
        self.failing_since_usec = -1
        self.test_ratio = 0.0


def test_ratio(innovation: float, variance: float, sigma: float) -> float:
    """innovation^2 / (sigma^2 * variance); inf for a non-positive variance."""
    if not variance > 0.0:
        return math.inf
    return innovation * innovation / (sigma * sigma * variance)


def age_s(now_usec: int, last_usec: int) -> float:
    """Seconds since `last_usec` (inf if never)."""
    return math.inf if last_usec < 0 else (now_usec - last_usec) * 1e-6
