"""A small UDP fault proxy: put it on any link to drop, delay, duplicate and reorder datagrams.

    client --(sends to LISTEN)--> proxy --(forwards to FORWARD)--> server
    client <--------------------- proxy <------------------------- server

The client is whoever last sent a datagram to the listen address (a restarted client takes over
at once); the proxy talks to the server from one socket of its own, so the server sees one peer.
Faults apply per direction: `to_server` (client -> server) and `to_client` (server -> client).
For the plant link the autopilot is the client (`--plant udpout:127.0.0.1:LISTEN`) and simplant
the server (`--link udpin:127.0.0.1:FORWARD`): `to_server` carries the controls, `to_client`
the sensors.

Each datagram, in order: outage (dropped while an outage is on), drop (probability), duplicate
(probability: a second copy right after the first), reorder (probability: held back until the
next datagram of that direction has gone, or `reorder_hold_ms`), delay (`delay_ms` plus a
uniform `[-jitter_ms, +jitter_ms]`, never negative; jitter may reorder, as netem's does). All
random draws come from one `random.Random(seed)` per direction, so a run is repeatable for the
same sequence of datagrams. Every queue is bounded (`max_queue`); what overflows is dropped and
counted. Standard library only.

    python -m quadsil.faultproxy --listen 127.0.0.1:4561 --forward 127.0.0.1:4560 --drop 0.05
"""

from __future__ import annotations

import argparse
import contextlib
import heapq
import json
import random
import selectors
import signal
import socket
import sys
import threading
import time
from dataclasses import asdict, dataclass, field, fields, replace

Addr = tuple[str, int]
TO_SERVER, TO_CLIENT = "to_server", "to_client"


@dataclass(frozen=True)
class Faults:
    """The faults of one direction. Probabilities in [0, 1], times in milliseconds."""

    drop: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    reorder_hold_ms: float = 20.0  # longest a reordered datagram waits for a successor

    def validate(self) -> None:
        for name in ("drop", "duplicate", "reorder"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], got {p}")
        for name in ("delay_ms", "jitter_ms", "reorder_hold_ms"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")

    @property
    def immediate(self) -> bool:
        """No datagram ever waits: the fast path, no scheduling."""
        return self.delay_ms == 0.0 and self.jitter_ms == 0.0 and self.reorder == 0.0


@dataclass
class DirectionStats:
    received: int = 0  # datagrams that arrived at the proxy
    forwarded: int = 0  # datagrams sent on (duplicates included)
    dropped: int = 0  # by the drop probability
    outage_dropped: int = 0  # during an outage
    duplicated: int = 0  # extra copies sent
    reordered: int = 0  # held back behind a later datagram
    delayed: int = 0  # that waited in the delay queue
    queue_full: int = 0  # dropped because the bounded queue was full
    send_errors: int = 0  # sendto failed (nobody listening: ICMP refused)
    bytes_forwarded: int = 0


@dataclass
class ProxyStats:
    to_server: DirectionStats = field(default_factory=DirectionStats)
    to_client: DirectionStats = field(default_factory=DirectionStats)
    client_changes: int = 0  # the client's address changed after the first
    outages: int = 0  # outages started
    no_client: int = 0  # server datagrams before any client was known (dropped)

    def as_dict(self) -> dict:
        return asdict(self)


def parse_addr(text: str) -> Addr:
    """'HOST:PORT' -> (host, port)."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"expected HOST:PORT, got {text!r}")
    return host, int(port)


class FaultProxy:
    """Relays datagrams between one client and one server, applying `Faults` per direction.

    `start()` binds and runs the relay in a daemon thread; `stop()` ends it and closes the
    sockets (bounded wait). `stats` is live (read it any time; `snapshot()` copies it).
    `outage(seconds)` drops everything both ways from now on for `seconds`."""

    def __init__(
        self,
        listen: Addr | str,
        forward: Addr | str,
        to_server: Faults | None = None,
        to_client: Faults | None = None,
        seed: int = 0,
        outage_at_s: float | None = None,
        outage_s: float = 0.5,
        max_queue: int = 10_000,
    ) -> None:
        self.listen_addr = parse_addr(listen) if isinstance(listen, str) else listen
        self.forward_addr = parse_addr(forward) if isinstance(forward, str) else forward
        self.faults = {TO_SERVER: to_server or Faults(), TO_CLIENT: to_client or Faults()}
        for f in self.faults.values():
            f.validate()
        if outage_s < 0 or (outage_at_s is not None and outage_at_s < 0):
            raise ValueError("outage times must be >= 0")
        self.rng = {TO_SERVER: random.Random(seed), TO_CLIENT: random.Random(seed + 1)}
        self.outage_at_s, self.outage_s = outage_at_s, outage_s
        self.max_queue = max_queue
        self.stats = ProxyStats()
        self.client: Addr | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._outage_until = -1.0
        self._first_rx: float | None = None
        self._outage_start: float | None = None  # the --outage-at outage, once the link is up
        # (due time, sequence, direction, payload): the delay queue of both directions
        self._queue: list[tuple[float, int, str, bytes]] = []
        self._seq = 0
        # per direction: a datagram held back for reordering, with its release deadline
        self._held: dict[str, tuple[float, bytes] | None] = {TO_SERVER: None, TO_CLIENT: None}
        self.listen_sock: socket.socket | None = None
        self.server_sock: socket.socket | None = None

    # --- life cycle -----------------------------------------------------------------------
    def start(self) -> FaultProxy:
        if self._thread is not None:
            return self  # already running (start() then `with`)
        self.listen_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.server_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.listen_sock.bind(self.listen_addr)
            self.server_sock.bind((self.listen_addr[0], 0))
        except OSError:
            self._close()
            raise
        self.listen_addr = self.listen_sock.getsockname()  # port 0 -> the port chosen
        for s in (self.listen_sock, self.server_sock):
            s.setblocking(False)
        self._thread = threading.Thread(target=self._run, name="faultproxy", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None
        self._close()

    def __enter__(self) -> FaultProxy:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _close(self) -> None:
        for s in (self.listen_sock, self.server_sock):
            if s is not None:
                s.close()

    @property
    def port(self) -> int:
        """The listen port (after start(), the real one if 0 was asked)."""
        return self.listen_addr[1]

    def outage(self, seconds: float) -> None:
        """Drop every datagram, both ways, for `seconds` from now."""
        with self._lock:
            self._outage_until = time.monotonic() + seconds
            self.stats.outages += 1

    def snapshot(self) -> ProxyStats:
        with self._lock:
            return ProxyStats(
                replace(self.stats.to_server),
                replace(self.stats.to_client),
                self.stats.client_changes,
                self.stats.outages,
                self.stats.no_client,
            )

    # --- the relay ------------------------------------------------------------------------
    def _run(self) -> None:
        assert self.listen_sock is not None and self.server_sock is not None
        sel = selectors.DefaultSelector()
        sel.register(self.listen_sock, selectors.EVENT_READ, TO_SERVER)
        sel.register(self.server_sock, selectors.EVENT_READ, TO_CLIENT)
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                self._release_due(now)
                wait = 0.05  # bounded, so stop() is seen
                due = self._next_due()
                if due is not None:
                    wait = max(0.0, min(wait, due - now))
                for key, _ in sel.select(wait):
                    self._drain(key.fileobj, key.data)  # type: ignore[arg-type]
        finally:
            sel.close()

    def _drain(self, sock: socket.socket, direction: str) -> None:
        for _ in range(256):  # bounded per wake-up, so the other direction is served too
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                continue  # ICMP port unreachable from an earlier send: not a datagram
            with self._lock:
                self._on_datagram(direction, data, addr, time.monotonic())

    def _on_datagram(self, direction: str, data: bytes, addr: Addr, now: float) -> None:
        st: DirectionStats = getattr(self.stats, direction)
        if direction == TO_SERVER:
            if self.client is not None and addr != self.client:
                self.stats.client_changes += 1
            self.client = addr
        elif addr != self.forward_addr:
            return  # not from the server: not ours to relay
        st.received += 1
        if self._first_rx is None:
            self._first_rx = now
            if self.outage_at_s is not None:
                self._outage_start = now + self.outage_at_s
        start = self._outage_start
        if start is not None and now >= start:
            self._outage_start = None
            self._outage_until = start + self.outage_s
            self.stats.outages += 1
        if now < self._outage_until:
            st.outage_dropped += 1
            return
        f, rng = self.faults[direction], self.rng[direction]
        if f.drop and rng.random() < f.drop:
            st.dropped += 1
            return
        copies = 1
        if f.duplicate and rng.random() < f.duplicate:
            copies = 2
            st.duplicated += 1
        if f.immediate:
            for _ in range(copies):
                self._send(direction, data)
            return
        if f.reorder and self._held[direction] is None and rng.random() < f.reorder:
            st.reordered += 1
            self._held[direction] = (now + f.reorder_hold_ms * 1e-3, data)
            copies -= 1
            if copies == 0:
                return
        for _ in range(copies):
            self._schedule(direction, data, now + self._delay_s(f, rng))
        held = self._held[direction]
        if held is not None and held[1] is not data:
            # the successor is on its way: the held datagram goes right behind it
            self._held[direction] = None
            self._schedule(direction, held[1], now + self._delay_s(f, rng) + 1e-6)

    @staticmethod
    def _delay_s(f: Faults, rng: random.Random) -> float:
        d = f.delay_ms
        if f.jitter_ms:
            d += rng.uniform(-f.jitter_ms, f.jitter_ms)
        return max(0.0, d) * 1e-3

    def _schedule(self, direction: str, data: bytes, due: float) -> None:
        st: DirectionStats = getattr(self.stats, direction)
        if len(self._queue) >= self.max_queue:
            st.queue_full += 1
            return
        if due > time.monotonic():
            st.delayed += 1
        self._seq += 1
        heapq.heappush(self._queue, (due, self._seq, direction, data))

    def _next_due(self) -> float | None:
        with self._lock:
            due = [self._queue[0][0]] if self._queue else []
            due += [h[0] for h in self._held.values() if h is not None]
            return min(due) if due else None

    def _release_due(self, now: float) -> None:
        with self._lock:
            for direction, held in self._held.items():
                if held is not None and held[0] <= now:
                    self._held[direction] = None
                    self._schedule(direction, held[1], now)
            while self._queue and self._queue[0][0] <= now:
                _, _, direction, data = heapq.heappop(self._queue)
                self._send(direction, data)

    def _send(self, direction: str, data: bytes) -> None:
        st: DirectionStats = getattr(self.stats, direction)
        if direction == TO_SERVER:
            sock, dest = self.server_sock, self.forward_addr
        else:
            sock, dest = self.listen_sock, self.client
            if dest is None:
                self.stats.no_client += 1
                return
        assert sock is not None
        try:
            sock.sendto(data, dest)
        except OSError:
            st.send_errors += 1
            return
        st.forwarded += 1
        st.bytes_forwarded += len(data)


# --- command line ----------------------------------------------------------------------------
_FAULT_FLAGS = {
    "drop": "drop probability",
    "delay_ms": "fixed delay, ms",
    "jitter_ms": "uniform +- jitter on the delay, ms",
    "duplicate": "duplicate probability",
    "reorder": "reorder probability (held behind the next datagram)",
    "reorder_hold_ms": "longest hold of a reordered datagram, ms (20)",
}


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="faultproxy",
        description="UDP fault proxy: relays between the client that sends to --listen and the "
        "server at --forward, with drop/delay/jitter/duplicate/reorder/outage faults. Fault "
        "options apply to both directions; --to-server-X / --to-client-X override one.",
    )
    p.add_argument("--listen", required=True, help="HOST:PORT the client sends to")
    p.add_argument("--forward", required=True, help="HOST:PORT of the server")
    for name, what in _FAULT_FLAGS.items():
        flag = name.replace("_", "-")
        p.add_argument(f"--{flag}", type=float, dest=name, help=f"{what}, both directions")
        for d in (TO_SERVER, TO_CLIENT):
            p.add_argument(
                f"--{d.replace('_', '-')}-{flag}", type=float, dest=f"{d}_{name}",
                help=argparse.SUPPRESS,
            )  # fmt: skip
    p.add_argument("--outage-at", type=float, help="start an outage S s after the first datagram")
    p.add_argument("--outage-s", type=float, default=0.5, help="outage length, s (0.5)")
    p.add_argument("--seed", type=int, default=0, help="random seed (0)")
    p.add_argument("--max-queue", type=int, default=10_000, help="bounded delay queue (10000)")
    p.add_argument("--duration", type=float, help="stop after S wall seconds")
    return p


def faults_from_args(args: argparse.Namespace, direction: str) -> Faults:
    values = {}
    for f in fields(Faults):
        v = getattr(args, f"{direction}_{f.name}", None)
        if v is None:
            v = getattr(args, f.name, None)
        if v is not None:
            values[f.name] = v
    return Faults(**values)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        proxy = FaultProxy(
            args.listen,
            args.forward,
            to_server=faults_from_args(args, TO_SERVER),
            to_client=faults_from_args(args, TO_CLIENT),
            seed=args.seed,
            outage_at_s=args.outage_at,
            outage_s=args.outage_s,
            max_queue=args.max_queue,
        )
        proxy.start()
    except (ValueError, OSError) as e:
        print(f"faultproxy: {e}", file=sys.stderr)
        return 2
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    print(
        f"faultproxy: {args.listen} <-> {args.forward}; to_server {proxy.faults[TO_SERVER]}; "
        f"to_client {proxy.faults[TO_CLIENT]}",
        flush=True,
    )
    with contextlib.suppress(KeyboardInterrupt):
        done.wait(args.duration)
    proxy.stop()
    print(f"faultproxy: stats {json.dumps(proxy.stats.as_dict())}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
