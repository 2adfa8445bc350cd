"""The lockstep driver: the plant steps only when the answer for step k has arrived.

Step k's frames go out; the plant waits for HIL_ACTUATOR_CONTROLS with time_usec = t_k and
integrates [t_k, t_k+1) with it. Without an answer within `lockstep_timeout_s` (wall) it
re-sends step k's frames (byte for byte, re-signed if signing is on) and keeps waiting: a step
is never taken unanswered. Simulated time runs as fast as the two ends answer.

Pacing (e.g. a `--speed-factor` that holds the simulation to N x real time) belongs in
`pace_step`: it runs once per step taken, after the plant has advanced, with the step index.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from quadsil import signing
from simplant.hil.transports import DRAIN_MAX

if TYPE_CHECKING:
    from simplant.hil.server import HilServer


def pace_step(srv: HilServer, k: int) -> None:
    """Called after step k-1 -> k was taken (k = srv.k). Lockstep runs unpaced: nothing to do
    here yet. The one place to hold simulated time back against the wall clock."""


def run_lockstep(srv: HilServer) -> None:
    """Exchange steps until the duration or stop(), one answer per step."""
    limit = srv._steps_limit()
    timeout = srv.config.lockstep_timeout_s
    c = srv.counters
    tr = srv.transport
    clock = srv.clock
    while not srv._stop and (limit is None or srv.k < limit):
        t_usec = srv.time_usec(srv.k)
        packets = srv._encode(srv.k)
        sent_at = srv._send(packets)
        deadline = sent_at + timeout
        got = None
        while got is None and not srv._stop:
            now = clock()
            if now >= deadline:
                if srv.encoder.mav.signing.sign_outgoing:  # a fresh signature, or a replay
                    packets = [signing.resign(f, srv.encoder.mav) for f in packets]
                sent_at = srv._send(packets)  # the same frames: never step unanswered
                c.resends += 1
                deadline = sent_at + timeout
                continue
            if not srv._wait(deadline - now):
                continue
            for _ in range(DRAIN_MAX):  # bounded: a flood cannot starve re-sends or stop
                data = tr.recv()
                if data is None:
                    break
                got = srv._handle_datagram(data, t_usec)
                if got is not None:
                    break
        if got is None:
            return
        c.round_trip.add(clock() - sent_at)
        c.controls += 1
        srv.last_actuators = got
        srv._advance(got.inputs, got.armed)
        pace_step(srv, srv.k)
