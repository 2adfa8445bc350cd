"""Lockstep speed of two autopilots on the same plant, in one run: simulated seconds per wall
second of simplant + quadsil's autopilot and of simplant + PX4 SITL (none_iris), 250 Hz,
`--speed-factor max`, the hover scenario on the ground, disarmed.

    QUADSIL_PEERS=../shared/peers .venv/bin/python -m bench.bench_px4_speed [--duration S]

The same run as `gs bench --lockstep --autopilot both` (groundstation/bench/px4_speed.py,
where the method is described). Prints the figures; asserts nothing.
PX4 missing: only quadsil's.
"""

from __future__ import annotations

import argparse
import sys

from groundstation.bench.px4_speed import SpeedConfig, run_speed, speed_text
from groundstation.sitl_px4 import Px4Missing, find_peers


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--duration", type=float, default=20.0, help="simulated seconds each")
    a = p.parse_args()
    try:
        find_peers()
        which = "both"
    except Px4Missing as e:
        print(f"PX4: skipped ({e})")
        which = "quadsil"
    print(speed_text(run_speed(SpeedConfig(autopilot=which, duration_s=a.duration))), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
