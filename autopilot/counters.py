"""The autopilot's event counters (printed at exit, in --timing-json and the timing topic)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class Counters:
    sensors: int = 0
    duplicate_sensors: int = 0
    stale_sensors: int = 0  # late copies of earlier steps: neither fused nor answered
    backlog_sensors: int = 0  # real time: fused and answered, not ticked (the loop was behind)
    time_jumps: int = 0
    control_ticks: int = 0
    deadline_misses: int = 0
    nonfinite_outputs: int = 0
    commands: int = 0
    rejected_commands: int = 0
    duplicate_commands: int = 0
    setpoints: int = 0
    rejected_setpoints: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)
