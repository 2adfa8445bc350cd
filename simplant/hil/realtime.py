"""The real-time driver: the plant steps on the wall clock with the latest controls.

Step k goes out at its absolute deadline t0 + k dt (lateness never accumulates). As soon as
the answer for t_k arrives it is integrated and step k+1 encoded, so only the send waits for
the deadline. Without that answer by the deadline: the latest controls, or zero inputs if they
are older than `stale_controls_s` (or there are none: the autopilot is starting or gone).
"""

from __future__ import annotations

import math
import sys
from typing import TYPE_CHECKING

from simplant.hil.actuators import Actuators
from simplant.hil.transports import DRAIN_MAX

if TYPE_CHECKING:
    from simplant.hil.server import HilServer

REORDER_WINDOW_US = 1_000_000  # real time: older controls within this window are reordered


def run_realtime(srv: HilServer) -> None:
    """Period k: send step k at its deadline t0 + k dt; as soon as the answer for t_k
    arrives, integrate [t_k, t_k+1) with it and encode step k+1, so only the send waits
    for the next deadline. Without that answer by the deadline: the latest controls, or
    zero if they are stale."""
    limit = srv._steps_limit()
    c = srv.counters
    tr = srv.transport
    clock = srv.clock
    dt = srv.dt_s
    late_after = 0.5 * dt
    stale_s = srv.config.stale_controls_s
    sent_ring: dict[int, float] = {}
    latest: Actuators | None = None
    latest_at = -math.inf
    _tighten_timer_slack()
    packets = srv._encode(srv.k)
    t0 = clock()
    while not srv._stop and (limit is None or srv.k < limit):
        k = srv.k
        t_usec = srv.time_usec(k)
        sent_at = srv._send(packets)
        srv.gc.after_send()
        lag = sent_at - (t0 + k * dt)
        c.step_lag.add(lag)
        if lag > late_after:
            c.late_steps += 1
        sent_ring[t_usec] = sent_at
        if len(sent_ring) > 64:
            sent_ring.pop(next(iter(sent_ring)))
        next_deadline = t0 + (k + 1) * dt  # absolute: lateness never accumulates
        stepped = False
        while not srv._stop:
            remaining = next_deadline - clock()
            if remaining <= 0.0:
                break
            if not srv._wait(remaining):
                continue
            for _ in range(DRAIN_MAX):  # bounded: a flood cannot hold up the deadline
                data = tr.recv()
                if data is None:
                    break
                a = srv._handle_datagram(data, None)
                if a is None:
                    continue
                now = clock()
                if latest is not None and (0 < latest.time_usec - a.time_usec <= REORDER_WINDOW_US):
                    c.stale_controls += 1  # reordered or duplicated late: keep the newer
                    continue
                t_sent = sent_ring.pop(a.time_usec, None)
                if t_sent is not None:
                    c.round_trip.add(now - t_sent)
                c.controls += 1
                latest, latest_at = a, now
                if not stepped and a.time_usec == t_usec:
                    srv._apply(a)
                    packets = srv._encode(srv.k)
                    stepped = True
        if srv._stop:
            return
        if not stepped:
            if latest is not None and clock() - latest_at <= stale_s:
                srv._apply(latest)
            else:
                srv._apply(None)  # the autopilot is silent or gone: zero inputs
                srv.last_actuators = latest
                if latest is None:
                    c.startup_steps += 1  # no controls yet: the autopilot is starting
                else:
                    c.zero_input_steps += 1
            packets = srv._encode(srv.k)


def _tighten_timer_slack() -> None:
    """Linux wakes sleepers up to 50 us late by default (timer slack); ask for 1 us so the
    real-time deadlines are met closely. Best effort: elsewhere nothing happens."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(29, 1000, 0, 0, 0)  # PR_SET_TIMERSLACK, ns
    except (OSError, AttributeError):
        pass
