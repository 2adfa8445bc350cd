"""Python's garbage collector kept out of the control window of a fixed-rate loop.

CPython's cyclic collector runs whenever allocations outnumber deallocations by a threshold
(700 by default), that is at an arbitrary point of whatever code allocates: in a 500 Hz loop
that is sometimes between the receive and the send, a stall of ours that no scheduler setting
removes (a young-generation pass over the start-up heap of numpy, pymavlink and zenoh objects
took 0.3-4 ms here; a full one tens of ms). The loops of simplant and the autopilot therefore:

1. at start-up, once everything is built: collect, then ``gc.freeze()`` — the start-up
   objects move to a permanent generation that no later collection scans;
2. switch automatic collection off (``gc.disable()``);
3. after each period's send (the inputs are on the wire; the next deadline is a period away),
   call :meth:`LoopGc.after_send`, which collects the young generations every ``every_ticks``
   periods and the rest every ``full_every_ticks``, timing each pass.

Reference counting still frees almost everything at once; only reference cycles wait for the
next pass, so memory stays bounded (the soak in docs/timing.md checks RSS). ``stop()``
restores the interpreter's defaults. One object per loop; not thread-safe by design (the loop
thread calls it; gc state is process-wide, so other threads are collected by these passes too).
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass, field


@dataclass
class LoopGc:
    """The collector policy of one loop thread, with the cost of its passes (us)."""

    every_ticks: int = 50  # young generations (0 and 1) every 50 periods: 10 Hz at 500 Hz
    full_every_ticks: int = 30_000  # what is not frozen, every 30 000 periods: 60 s at 500 Hz
    enabled: bool = True  # False: the interpreter's own policy, untouched
    collections: int = 0
    max_us: float = 0.0
    total_us: float = 0.0
    _ticks: int = field(default=0, repr=False)
    _started: bool = field(default=False, repr=False)

    def __post_init__(self) -> None:
        if self.every_ticks < 1 or self.full_every_ticks < self.every_ticks:
            raise ValueError(
                f"every_ticks >= 1 and full_every_ticks >= every_ticks, got "
                f"{self.every_ticks}, {self.full_every_ticks}"
            )

    def start(self) -> None:
        """After start-up: collect, freeze what exists, stop automatic collection."""
        if not self.enabled or self._started:
            return
        gc.collect()
        gc.freeze()
        gc.disable()
        self._started = True

    def after_send(self) -> None:
        """Called once per period, after the send: collect on schedule, timed."""
        if not self._started:
            return
        self._ticks += 1
        if self._ticks % self.every_ticks:
            return
        t0 = time.perf_counter()
        gc.collect(2 if self._ticks % self.full_every_ticks == 0 else 1)
        us = (time.perf_counter() - t0) * 1e6
        self.collections += 1
        self.total_us += us
        if us > self.max_us:
            self.max_us = us

    def stop(self) -> None:
        """Restore the interpreter's defaults (automatic collection, nothing frozen)."""
        if not self._started:
            return
        gc.unfreeze()
        gc.enable()
        self._started = False

    def report(self) -> dict[str, float | int | bool]:
        """For the timing reports: how often it collected and what that cost."""
        return {
            "managed": self._started or self.collections > 0,
            "collections": self.collections,
            "max_us": round(self.max_us, 1),
            "mean_us": round(self.total_us / self.collections, 1) if self.collections else 0.0,
        }
