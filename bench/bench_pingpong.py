"""The floor of a lockstep hand-over: a bare UDP ping-pong between two pinned processes.

    .venv/bin/python -m bench.bench_pingpong [--round-trips 20000] [--spin-us 0 300]

Two processes on loopback (the parent on the first allowed CPU, the child on the second),
a 300-byte datagram one way and a 60-byte answer back, as a HIL step and its
HIL_ACTUATOR_CONTROLS. Each side waits either in `select()` (woken by the kernel) or by
polling its socket for up to --spin-us before blocking (what `simplant/autopilot --spin-us`
do). Prints the mean round trip per mode: what two wake-ups cost against two polls, with no
Python work in between. A benchmark measures; it asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import select
import socket
import time

PING, PONG = 300, 60


def _wait(sock: socket.socket, spin_s: float) -> bool:
    if spin_s:
        end = time.perf_counter() + spin_s
        while time.perf_counter() < end:
            if select.select([sock], [], [], 0.0)[0]:
                return True
    return bool(select.select([sock], [], [], 1.0)[0])


def _sock() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


def round_trip_us(n: int, spin_s: float) -> float:
    """Mean round trip (us) over n ping-pongs; lost datagrams (a 1 s stall) are re-sent."""
    a, b = _sock(), _sock()
    cpus = sorted(os.sched_getaffinity(0))
    pid = os.fork()
    if pid == 0:  # the echo side
        try:
            os.sched_setaffinity(0, {cpus[-1]})
            while True:
                if not _wait(b, spin_s):
                    continue
                data = b.recv(2048)
                if data == b"stop":
                    break
                b.sendto(data[:PONG], a.getsockname())
        finally:
            os._exit(0)
    try:
        os.sched_setaffinity(0, {cpus[0]})
        payload = b"x" * PING
        t0 = time.perf_counter()
        for _ in range(n):
            a.sendto(payload, b.getsockname())
            while not _wait(a, spin_s):
                a.sendto(payload, b.getsockname())
            a.recv(2048)
        dt = time.perf_counter() - t0
    finally:
        a.sendto(b"stop", b.getsockname())
        os.waitpid(pid, 0)
        os.sched_setaffinity(0, set(cpus))
        a.close()
        b.close()
    return dt / n * 1e6


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--round-trips", type=int, default=20000)
    p.add_argument("--spin-us", type=float, nargs="+", default=[0.0, 300.0])
    a = p.parse_args(argv)
    for spin in a.spin_us:
        rt = round_trip_us(a.round_trips, spin * 1e-6)
        how = "select() wake-ups" if spin == 0 else f"polling up to {spin:g} us"
        print(f"loopback ping-pong, {how}: round trip {rt:.1f} us (load {os.getloadavg()[0]:.1f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
