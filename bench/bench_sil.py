"""Lockstep speed of the real processes: simplant + autopilot over UDP (issue 4's benchmark).

    .venv/bin/python -m bench.bench_sil [--rate 500] [--duration 20]

Prints simulated seconds per wall second for the paper's run on ground truth and on the
sensor-based estimator, with zenoh telemetry off and on. Target: at least 10x at 500 Hz.
"""

from __future__ import annotations

import argparse
import json
import os

from experiments.sil import HERE, run_sil, tracking_metrics


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rate", type=float, default=500.0)
    ap.add_argument("--duration", type=float, default=20.0)
    a = ap.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f} (2 cores)")
    rows = []
    for est in ("truth", "ekf"):
        for zenoh in (False, True):
            run = run_sil(
                params=HERE / f"paper_{est}.toml",
                rate_hz=a.rate,
                duration_s=a.duration,
                zenoh=zenoh,
            )
            m = tracking_metrics(run)
            row = {
                "estimator": est,
                "zenoh": zenoh,
                "rate_hz": a.rate,
                "sim_s": round(float(run.t[-1]), 3),
                "wall_s": round(run.wall_s, 2),
                "speed_factor": round(run.speed_factor(), 2),
                "steps_per_s": round(len(run.t) / run.wall_s),
                "rms_position_error_m": round(m["rms_position_error_m"] or float("nan"), 4),
            }
            rows.append(row)
            print(json.dumps(row))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
