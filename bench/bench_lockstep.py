"""Lockstep speed of the real `simplant` process against a trivial pymavlink peer, and the
plant-side cost of one exchange step split into its parts.

    .venv/bin/python -m bench.bench_lockstep [--steps N] [--rate HZ] [--quick] [--json]

Target (issue 2): lockstep above 2,000 steps/s. The peer answers every HIL_SENSOR at once
(hover thrust, armed), so the figure is the plant's own speed plus one loopback round trip.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import time
import timeit
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink

from quadsil import supervise, wire

TARGET_STEPS_PER_S = 2000.0
REPO = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_process(steps: int, rate_hz: float = 500.0, scenario: str = "paper") -> dict:
    """Start `python -m simplant`, do `steps` lockstep exchanges, return figures."""
    port = _free_port()
    proc = supervise.spawn(
        [
            sys.executable,
            "-m",
            "simplant",
            "--link",
            f"udpin:127.0.0.1:{port}",
            "--rate",
            f"{rate_hz:g}",
            "--scenario",
            scenario,
            "--speed-factor",
            "max",
        ],
        cwd=REPO,
        env=supervise.python_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = proc.stdout.readline()  # the status line: the port is bound
        if not line.startswith("simplant: link"):
            raise RuntimeError(f"simplant did not start: {line}{proc.stderr.read()}")
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(5.0)
        mav = mavlink.MAVLink(None, 1, 1)
        rx = mavlink.MAVLink(None)
        addr = ("127.0.0.1", port)
        sock.sendto(mav.heartbeat_encode(2, 12, 0, 0, 0).pack(mav), addr)
        controls = [0.8 * 9.81 / wire.THRUST_MAX_N] + [0.0] * 15
        armed, lockstep = wire.MAV_MODE_FLAG_SAFETY_ARMED, wire.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
        sensor_id = mavlink.MAVLINK_MSG_ID_HIL_SENSOR
        done = 0
        t0 = 0.0
        while done < steps:
            data, _ = sock.recvfrom(65535)
            for m in rx.parse_buffer(data) or []:
                if m.get_msgId() == sensor_id:
                    if done == 0:
                        t0 = time.perf_counter()
                    msg = mav.hil_actuator_controls_encode(m.time_usec, controls, armed, lockstep)
                    sock.sendto(msg.pack(mav), addr)
                    mav.seq = (mav.seq + 1) & 0xFF
                    done += 1
        wall = time.perf_counter() - t0
        sock.close()
    finally:
        out = supervise.finish(proc, 10.0, signal.SIGTERM)
    stats = {}
    for ln in out.splitlines():
        if ln.startswith("simplant: stats "):
            stats = json.loads(ln[len("simplant: stats ") :])
    return {
        "steps": steps,
        "wall_s": wall,
        "steps_per_s": steps / wall,
        "speed_factor": steps / rate_hz / wall,
        "round_trip_us": stats.get("round_trip_us", {}),
        "resends": stats.get("resends"),
        "exit_code": proc.returncode,
    }


def plant_side_costs(number: int = 3000) -> dict[str, float]:
    """Best-of-5 us per call of each part of one exchange step, in-process."""
    from simplant import hil
    from simplant.plant import Plant

    plant = Plant.from_files(scenario="paper")  # airborne, disturbances on
    enc = hil.Encoder()
    home = hil._plant_home(plant)
    u = (7.848, 0.0, 0.0, 0.0)
    state = plant.step(u, 0.002)
    sensors = plant.sample_sensors()
    mav = mavlink.MAVLink(None, 1, 1)
    ctrl = bytes(mav.hil_actuator_controls_encode(0, [0.5] + [0.0] * 15, 128, 1).pack(mav))
    parser = hil.DatagramParser()

    def best(fn) -> float:
        return min(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6

    return {
        "plant.step (2 RK4 substeps)": best(lambda: plant.step(u, 0.002)),
        "plant.sample_sensors": best(plant.sample_sensors),
        "truth_from_state": best(lambda: hil.truth_from_state(state, home, 9.81)),
        "encode all frames of a step": best(lambda: enc.step_frames(0, state, sensors, home, 9.81)),
        "parse + decode HIL_ACTUATOR_CONTROLS": best(
            lambda: hil.decode_actuators(parser.parse(ctrl)[0])
        ),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--rate", type=float, default=500.0)
    ap.add_argument("--quick", action="store_true", help="2000 steps, fewer repeats")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    a = ap.parse_args(argv)
    steps = 2000 if a.quick else a.steps
    costs = plant_side_costs(500 if a.quick else 3000)
    res = run_process(steps, a.rate)
    if a.json:
        print(json.dumps({"process": res, "plant_side_us": costs}))
        return 0
    print("plant-side cost of one exchange step (in-process, best of 5):")
    for k, v in costs.items():
        print(f"  {k:40s} {v:8.1f} us")
    rt = res["round_trip_us"]
    print(
        f"lockstep, real process vs trivial peer, {steps} steps at {a.rate:g} Hz: "
        f"{res['steps_per_s']:.0f} steps/s ({res['speed_factor']:.1f}x real time), "
        f"target > {TARGET_STEPS_PER_S:.0f} steps/s: "
        f"{'met' if res['steps_per_s'] > TARGET_STEPS_PER_S else 'MISSED'}"
    )
    if rt.get("count"):
        print(
            f"  plant round trip HIL_SENSOR sent -> controls received: p50 {rt['p50']:.0f} us, "
            f"p99 {rt['p99']:.0f} us, max {rt['max']:.0f} us; resends {res['resends']}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
