"""Lockstep speed of two autopilots on the same plant, in one run: simulated seconds per wall
second of simplant + quadsil's autopilot and of simplant + PX4 SITL (none_iris), 250 Hz,
`--speed-factor max`, the hover scenario on the ground, disarmed (every loop runs: sensors,
estimator, controllers, PX4's logger lockstep).

    QUADSIL_PEERS=../shared/peers .venv/bin/python -m bench.bench_px4_speed [--duration S]

The figure is the plant's `steps / rate / stepping_wall_s` (simplant's own stats); PX4's
includes its boot (free-run at one step per period of wall time until its first answer,
about 40 steps). Prints the figures; asserts nothing. PX4 missing: only quadsil's.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from quadsil import supervise

REPO = Path(__file__).resolve().parents[1]
RATE_HZ = 250.0
PX4_INSTANCE = 7  # tests/peers.py px4_sitl_launcher: never at the same time as the tests


def _stats(log_text: str) -> dict:
    line = next(x for x in log_text.splitlines() if x.startswith("simplant: stats "))
    return json.loads(line[len("simplant: stats ") :])


def quadsil(duration_s: float) -> dict:
    from tests.conftest import free_udp_port

    port = free_udp_port()
    env = supervise.python_env()
    plant = supervise.spawn(
        [sys.executable, "-m", "simplant", "--link", f"udpin:127.0.0.1:{port}", "--rate",
         f"{RATE_HZ:g}", "--duration", f"{duration_s:g}", "--speed-factor", "max"],
        cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    ap = supervise.spawn(
        [sys.executable, "-m", "autopilot", "--plant", f"udpout:127.0.0.1:{port}", "--rate",
         f"{RATE_HZ:g}", "--gcs", "none", "--api", "none", "--no-zenoh"],
        cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        out, _ = plant.communicate(timeout=600)
    finally:
        supervise.finish(ap, 10.0, signal.SIGINT)
    return _stats(out)


def px4(duration_s: float) -> dict | None:
    from groundstation.sitl_px4 import Px4Missing, Px4Sitl, Px4SitlConfig, find_peers

    try:
        peers = find_peers()
    except Px4Missing as e:
        print(f"PX4: skipped ({e})")
        return None
    with tempfile.TemporaryDirectory() as tmp:
        more = ["--duration", f"{duration_s:g}"]
        cfg = Px4SitlConfig(instance=PX4_INSTANCE, log_dir=Path(tmp), peers=peers,
                            speed_factor="max", plant_args=more)  # fmt: skip
        with Px4Sitl(cfg) as sitl:
            plant = sitl.children[0]
            end = time.monotonic() + 600
            while plant.alive() and time.monotonic() < end:
                time.sleep(0.2)
        return _stats((Path(tmp) / "simplant.log").read_text())


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--duration", type=float, default=20.0, help="simulated seconds each")
    a = p.parse_args()
    rows = {"quadsil": quadsil(a.duration), "px4": px4(a.duration)}
    print(f"lockstep, {RATE_HZ:g} Hz, {a.duration:g} s simulated each, hover, disarmed:")
    for name, s in rows.items():
        if s is None:
            continue
        speed = s["steps"] / RATE_HZ / s["stepping_wall_s"]
        rt = s["round_trip_us"]
        print(f"  {name:8s} {speed:5.2f} sim s / wall s  ({s['steps']} steps in "
              f"{s['stepping_wall_s']:.1f} s; round trip p50 {rt['p50']:.0f} us, p99 "
              f"{rt['p99']:.0f} us; free-run {s.get('freerun_steps', 0)} steps)")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
