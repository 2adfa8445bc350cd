"""The lockstep driver: the plant steps only when the answer for step k has arrived.

Step k's frames go out; the plant waits for HIL_ACTUATOR_CONTROLS with time_usec = t_k and
integrates [t_k, t_k+1) with it. Simulated time runs as fast as the two ends answer.

- Datagram links: without an answer within `lockstep_timeout_s` (wall) step k's frames are
  re-sent (byte for byte, re-signed if signing is on): a step is never taken unanswered.
- Reliable links (TCP): nothing is re-sent (PX4 would not answer a repeated time_usec); the
  wait goes on and `answer_waits` counts each timeout. When a TCP client disconnects the
  plant waits for the next one and sends it step k again. Serial lines re-send as UDP does
  (bytes are lost on line noise, and when the far end opens the port).
- `freerun_until_answer` (PX4's boot): until the peer's first answer (again after each new
  stream client), step k goes out once per period of wall time and is taken with zero inputs
  when unanswered (`freerun_steps`); from the first answer on, strict lockstep. Answers older
  than t_k (PX4 may lag a few steps right after its boot) are dropped as stale.

Pacing: `pace_step` runs once per step taken, after the plant has advanced, and holds
simulated time to `speed_factor` x wall time (`--speed-factor`, PX4_SIM_SPEED_FACTOR;
simplant.pacing); with inf ("max") it returns at once.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from quadsil import signing
from simplant.hil.transports import DRAIN_MAX

if TYPE_CHECKING:
    from simplant.hil.actuators import Actuators
    from simplant.hil.server import HilServer


def pace_step(srv: HilServer, k: int) -> None:
    """Called after step k-1 -> k was taken (k = srv.k): sleep until the wall clock has
    caught up with k steps at the speed factor. The one place that holds simulated time
    back against the wall clock."""
    srv.pacer.pace(k * srv.dt_s)


def run_lockstep(srv: HilServer) -> None:
    """Exchange steps until the duration or stop(), one answer per step (see above)."""
    limit = srv._steps_limit()
    timeout = srv.config.lockstep_timeout_s
    freerun = srv.config.freerun_until_answer
    c = srv.counters
    tr = srv.transport
    clock = srv.clock
    booting = freerun
    clients = getattr(tr, "connections", 0)
    while not srv._stop and (limit is None or srv.k < limit):
        t_usec = srv.time_usec(srv.k)
        packets = srv._encode(srv.k)
        sent_at = srv._send(packets)
        srv.gc.after_send()
        got = None
        while got is None and not srv._stop:
            if tr.stream and tr.peer is None:  # the client left: wait for the next one
                c.disconnects += 1
                if not srv._wait_for_peer():
                    return
            if getattr(tr, "connections", 0) != clients:  # a new client: it boots afresh
                clients = tr.connections
                c.peer_changes += 1
                booting = freerun
                sent_at = srv._send(packets)  # step k again, to the newcomer
            deadline = sent_at + (srv.dt_s if booting else timeout)
            got, booting = _receive(srv, t_usec, deadline, booting)
            if got is not None or srv._stop or (tr.stream and tr.peer is None):
                continue
            if booting:
                break  # unanswered while the peer boots: take the step with zero inputs
            if tr.reliable:  # TCP: the answer is on its way or the peer is stuck
                c.answer_waits += 1
                sent_at = clock()
                continue
            if srv.encoder.mav.signing.sign_outgoing:  # a fresh signature, or a replay
                packets = [signing.resign(f, srv.encoder.mav) for f in packets]
            sent_at = srv._send(packets)  # the same frames: never step unanswered
            c.resends += 1
        if srv._stop:
            return
        if got is not None:
            c.round_trip.add(clock() - sent_at)
            c.controls += 1
        else:
            c.freerun_steps += 1
        srv._apply(got)
        pace_step(srv, srv.k)


def _receive(
    srv: HilServer, t_usec: int, deadline: float, booting: bool
) -> tuple[Actuators | None, bool]:
    """Read until the answer for t_usec, the deadline, stop() or a disconnect: (the answer or
    None, still booting). While booting any answer ends the boot (it may be for an older step:
    then lockstep waits on for t_usec)."""
    tr = srv.transport
    clock = srv.clock
    while not srv._stop:
        now = clock()
        if now >= deadline:
            break
        if not srv._wait(deadline - now):
            continue
        for _ in range(DRAIN_MAX):  # bounded: a flood cannot starve re-sends or stop
            data = tr.recv()
            if data is None:
                if tr.stream and tr.peer is None:
                    return None, booting
                break
            a = srv._handle_datagram(data, None if booting else t_usec)
            if a is None:
                continue
            if a.time_usec == t_usec:
                return a, False
            if booting:  # the peer answers now (an older step): strict lockstep from here
                booting = False
                srv.counters.stale_controls += 1
    return None, booting
