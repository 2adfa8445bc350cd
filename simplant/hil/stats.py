"""Statistics and counters of the HIL link (printed at exit; read by tests and benchmarks)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

NAN = float("nan")


class LatencyStats:
    """Histogram of durations with 1 us bins up to 100 ms (above: one overflow bin) plus the
    exact max; percentiles in us. O(1) per sample, fixed memory, fit for hours at 1 kHz."""

    NBINS = 100_000

    def __init__(self) -> None:
        self.bins = [0] * (self.NBINS + 1)
        self.count = 0
        self.max_us = 0.0
        self.sum_us = 0.0

    def add(self, seconds: float) -> None:
        us = seconds * 1e6
        if us < 0.0:
            us = 0.0
        i = int(us)
        self.bins[i if i < self.NBINS else self.NBINS] += 1
        self.count += 1
        self.sum_us += us
        if us > self.max_us:
            self.max_us = us

    def percentile(self, p: float) -> float:
        """p in [0, 100] -> duration in us (bin centre; the max for the top bin)."""
        if self.count == 0:
            return NAN
        rank = max(1, math.ceil(p / 100.0 * self.count))
        acc = 0
        for i, n in enumerate(self.bins):
            acc += n
            if acc >= rank:
                return min(i + 0.5, self.max_us) if i < self.NBINS else self.max_us
        return self.max_us

    def summary(self) -> dict[str, float]:
        if self.count == 0:
            return {"count": 0}
        return {
            "count": self.count,
            "mean": self.sum_us / self.count,
            "p50": self.percentile(50),
            "p90": self.percentile(90),
            "p99": self.percentile(99),
            "p999": self.percentile(99.9),
            "max": self.max_us,
        }


@dataclass
class HilCounters:
    """What the link saw. Printed at exit; read by tests and benchmarks."""

    steps: int = 0  # physics exchange steps taken
    sent_frames: int = 0
    resends: int = 0  # lockstep: step k re-sent after a timeout
    controls: int = 0  # HIL_ACTUATOR_CONTROLS accepted
    stale_controls: int = 0  # ignored: wrong/old time_usec (lockstep), reordered (real time)
    nonfinite_controls: int = 0  # messages with NaN/inf among controls[0..3] (read as 0)
    rejected_motor_commands: int = 0  # quad_x: NaN/inf or outside [0, 1]; last ones held
    malformed: int = 0  # bad CRC, bad prefix, truncated, unknown id
    other_messages: int = 0  # valid MAVLink we do not use (HEARTBEAT, ...)
    late_steps: int = 0  # real time: sent more than half a period after the deadline
    zero_input_steps: int = 0  # real time: zero inputs because the controls went stale
    startup_steps: int = 0  # real time: zero inputs before the first controls arrived
    peer_changes: int = 0  # the peer's address changed (autopilot restarted)
    foreign_datagrams: int = 0  # valid MAVLink from someone else while the peer is alive
    disconnects: int = 0  # stream links: the client went away (the plant waits for the next)
    freerun_steps: int = 0  # lockstep: taken unanswered with zero inputs while the peer boots
    answer_waits: int = 0  # lockstep, stream links: lockstep_timeout_s passed unanswered
    round_trip: LatencyStats = field(default_factory=LatencyStats)  # HIL_SENSOR -> controls
    step_lag: LatencyStats = field(default_factory=LatencyStats)  # real time: send - deadline
    stepping_wall_s: float = 0.0  # wall time from the first step sent to the last one taken
    paced_sleep_s: float = 0.0  # lockstep: wall time slept to hold the speed factor
    gc: dict[str, Any] = field(default_factory=dict)  # quadsil.gcpolicy report of the loop

    def summary(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            k: getattr(self, k)
            for k in (
                "steps",
                "sent_frames",
                "resends",
                "controls",
                "stale_controls",
                "nonfinite_controls",
                "rejected_motor_commands",
                "malformed",
                "other_messages",
                "late_steps",
                "zero_input_steps",
                "startup_steps",
                "peer_changes",
                "foreign_datagrams",
                "disconnects",
                "freerun_steps",
                "answer_waits",
            )
        }
        d["stepping_wall_s"] = round(self.stepping_wall_s, 6)
        d["paced_sleep_s"] = round(self.paced_sleep_s, 6)
        d["round_trip_us"] = self.round_trip.summary()
        if self.step_lag.count:
            d["step_lag_us"] = self.step_lag.summary()
        if self.gc:
            d["gc"] = self.gc
        return d
