"""The telemetry tap's cost, measured: `python -m autopilot.telemetry_bench` (docs/telemetry.md).

A loop at the control rate publishing at the default topic rates through a real tap to a
subscriber process: what the tap costs the loop thread and what reaches the subscriber.
"""

from __future__ import annotations

import math
import socket
import subprocess
import sys
import time
from typing import Any

from autopilot.telemetry import NullTelemetry, Telemetry, TelemetryConfig

_SUBSCRIBER_SCRIPT = """
import json, sys, time, zenoh
c = zenoh.Config()
c.insert_json5("mode", '"peer"')
c.insert_json5("scouting/multicast/enabled", "false")
c.insert_json5("listen/endpoints", "[]")
c.insert_json5("connect/endpoints", json.dumps([sys.argv[1]]))
n = [0]
with zenoh.open(c) as s:
    sub = s.declare_subscriber("quadsil/**", lambda x: n.__setitem__(0, n[0] + 1))
    print("ready", flush=True)
    sys.stdin.readline()
    time.sleep(0.2)
    print(n[0], flush=True)
"""


def _bench_payloads() -> dict[str, Any]:
    from autopilot.telemetry_schema import (
        control_payload,
        observer_payload,
        reference_payload,
        state_payload,
        status_payload,
    )
    from autopilot.types import ControlOutput, Reference, VehicleState

    st = VehicleState((1.0, 2.0, 3.0), (0.1, 0.2, 0.3), (0.01, 0.02, 0.3), (0.0,) * 3, (0.0,) * 3)
    out = ControlOutput(
        (7.9, 0.1, -0.2, 0.05),
        (7.9, 0.1, -0.2, 0.05),
        {
            "e1": (0.01, 0.02, 0.03),
            "e3": (0.001, 0.002, 0.003),
            "lambda1": (0.0, 0.0, 0.0),
            "lambda3": (0.0, 0.0, 0.0),
            "phi_d": 0.01,
            "theta_d": 0.02,
            "D_t_hat": (0.8, 0.8, 0.8),
            "D_tau_hat": (3.2, 3.2, 3.2),
            "W1_norm": 0.12,
            "W2_norm": 0.05,
        },
    )
    return {
        "state": lambda: state_payload(st, st, "ekf"),
        "reference": lambda: reference_payload(Reference(), "paper"),
        "control": lambda: control_payload(out, "ft"),
        "observer": lambda: observer_payload(out, "ft"),
        "status": lambda: status_payload(True, "mission", None, True, True),
    }


def _work(n: int) -> float:
    """Stand-in for estimator + controller math: pure-Python float work."""
    x = 0.1
    for _ in range(n):
        x = math.sin(x) * 0.5 + math.cos(x) * 0.25 + 0.1
    return x


_ECHO_SCRIPT = """
import socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", 0))
print(s.getsockname()[1], flush=True)
while True:
    d, a = s.recvfrom(64)
    if d == b"q":
        break
    s.sendto(d, a)
"""


def benchmark(
    sim_s: float = 10.0,
    loop_hz: float = 500.0,
    work_iters: int = 1000,
    realtime_s: float = 3.0,
    port: int | None = None,
) -> dict[str, dict[str, float]]:
    """Measure the tap at the default rates, a subscriber in another process, and a loop at
    `loop_hz` doing `work_iters` of float math (~100 us) per iteration, three ways:

    - `lockstep`: back to back, each iteration waiting for a UDP echo from another process
      (a plant that computes nothing): the worker runs while the loop waits, as in lockstep;
    - `cpu_bound`: back to back with no wait at all (the worst case: the worker only gets the
      GIL when the interpreter forces a switch, so it sheds samples instead of slowing the
      loop);
    - `realtime`: sleeping to each deadline for `realtime_s`; lateness of the wake-ups.

    Cost = (with the tap - with NullTelemetry) per iteration, as a fraction of the 1/loop_hz
    budget, in wall time (what the loop feels, noisy on a loaded machine) and in CPU time of
    the whole process (all threads, zenoh's own included: the robust figure). Prints and
    returns the figures."""

    from autopilot.timing import LoopTiming, TimingStat

    if port is None:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
    endpoint = f"tcp/127.0.0.1:{port}"
    makers = _bench_payloads()
    dt = 1.0 / loop_hz
    clock = time.perf_counter

    def run(tel: Telemetry | NullTelemetry, n_iter: int, wait: Any) -> dict[str, float]:
        lt = LoopTiming(loop_hz)
        late = TimingStat(n_iter)
        step = TimingStat(n_iter)
        tap_s, pub_s, calls = 0.0, 0.0, 0
        dropped0 = tel.dropped
        cpu0 = time.process_time()  # all threads of this process, zenoh's included
        t0 = clock()
        t_prev = t0
        for k in range(n_iter):
            t = k * dt
            lt.tick(t)
            now = clock()
            step.add((now - t_prev) * 1e6)
            t_prev = now
            lateness = wait(t0 + t)
            if lateness is not None:
                late.add(lateness * 1e6)
            a = clock()
            _work(work_iters)
            b = clock()
            for topic, make in makers.items():
                if tel.should_publish(topic, t):
                    payload = make()
                    p0 = clock()
                    tel.publish(topic, t, payload)
                    pub_s += clock() - p0
                    calls += 1
            if tel.should_publish("timing", t):
                payload = lt.payload()
                p0 = clock()
                tel.publish("timing", t, payload)
                pub_s += clock() - p0
                calls += 1
            tap_s += clock() - b
            lt.add("controller_us", (b - a) * 1e6)
        wall = clock() - t0
        if isinstance(tel, Telemetry):  # the worker's backlog is part of this run's cost
            while tel.stats()["queued"]:
                time.sleep(0.002)
        cpu = time.process_time() - cpu0
        out = {
            "wall_s": wall,
            "cpu_us_per_iteration": cpu / n_iter * 1e6,
            "samples": calls,
            "dropped": tel.dropped - dropped0,
            "publish_call_us": pub_s / max(calls, 1) * 1e6,
            "caller_us_per_iteration": tap_s / n_iter * 1e6,
            "loop_us_per_iteration": wall / n_iter * 1e6,
        }
        s50, s99, s999 = step.percentiles((50.0, 99.0, 99.9))
        out.update(iter_p50_us=s50, iter_p99_us=s99, iter_p999_us=s999, iter_max_us=step.max)
        if late.count:
            p50, p99 = late.percentiles((50.0, 99.0))
            out.update(wake_late_p50_us=p50, wake_late_p99_us=p99, wake_late_max_us=late.max)
        return out

    echo_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    echo_sock.settimeout(1.0)

    def echo_wait(_deadline: float) -> None:
        echo_sock.sendto(b"x", echo_addr)
        echo_sock.recvfrom(64)

    def no_wait(_deadline: float) -> None:
        return None

    def sleep_wait(deadline: float) -> float:
        rest = deadline - clock()
        if rest > 0.0:
            time.sleep(rest)
        return clock() - deadline

    procs = [
        subprocess.Popen(
            [sys.executable, "-c", script, *args],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        for script, args in ((_SUBSCRIBER_SCRIPT, (endpoint,)), (_ECHO_SCRIPT, ()))
    ]
    sub, echo = procs
    results: dict[str, dict[str, float]] = {}
    tel = Telemetry(1, TelemetryConfig(listen=(endpoint,)))
    try:
        assert sub.stdout is not None and sub.stdin is not None and echo.stdout is not None
        sub.stdout.readline()  # "ready"
        echo_addr = ("127.0.0.1", int(echo.stdout.readline()))
        time.sleep(0.3)  # let the subscription propagate
        n_sim = round(sim_s * loop_hz)
        cpu0 = time.process_time()
        for name, n, wait in (
            ("lockstep", n_sim, echo_wait),
            ("cpu_bound", n_sim, no_wait),
            ("realtime", round(realtime_s * loop_hz), sleep_wait),
        ):
            null = min((run(NullTelemetry(), n, wait) for _ in range(2)), key=lambda r: r["wall_s"])
            tap = run(tel, n, wait)
            r = {f"tap_{k}": v for k, v in tap.items()}
            r.update(
                {
                    f"null_{k}": v
                    for k, v in null.items()
                    if k.startswith(("loop", "wake", "iter", "cpu"))
                }
            )
            extra = tap["loop_us_per_iteration"] - null["loop_us_per_iteration"]
            extra_cpu = tap["cpu_us_per_iteration"] - null["cpu_us_per_iteration"]
            r["tap_wall_cost_us_per_iteration"] = extra
            r["tap_wall_cost_fraction_of_budget"] = extra * 1e-6 * loop_hz
            r["tap_cpu_cost_us_per_iteration"] = extra_cpu
            r["tap_cpu_cost_fraction_of_budget"] = extra_cpu * 1e-6 * loop_hz
            results[name] = r
        cpu_used = time.process_time() - cpu0
        sub.stdin.write("\n")
        sub.stdin.flush()
        received = int(sub.stdout.readline() or 0)
    finally:
        tel.close()
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait(5)
        echo_sock.close()
    results["tap"] = {
        "samples_sent": sum(tel.sent),
        "samples_received_by_subscriber": received,
        "dropped_total": tel.dropped,
        "worker_cpu_us_per_sample": tel.worker_cpu_s / max(sum(tel.sent), 1) * 1e6,
        "process_cpu_s": cpu_used,
    }
    print(f"telemetry tap at the default rates, loop {loop_hz:g} Hz, ~{work_iters} work iters")
    for name, r in results.items():
        print(f"[{name}]")
        for k, v in r.items():
            print(f"  {k:34s} {v:.4g}" if isinstance(v, float) else f"  {k:34s} {v}")
    return results



if __name__ == "__main__":
    benchmark()
