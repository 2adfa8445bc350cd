"""How closely `gs sitl --speed-factor F` holds simulated time to F x wall time.

    .venv/bin/python -m bench.bench_speed_factor [--factors 1 5] [--seconds 30] [--json]

Starts the real `gs sitl` (simplant + autopilot, lockstep, free loopback ports) at each
factor, waits until it is ready, then reads the autopilot's ATTITUDE stream on the GCS port
for `--seconds` of wall time: simulated time is ATTITUDE.time_boot_ms (the autopilot's clock,
the plant's in lockstep), wall time the moment each message arrived. Prints, per factor, the
simulated and wall seconds, their ratio over F (1.0 = exact) and the plant's time slept to
hold the pace (`paced_sleep_s` of `simplant: stats`: near 0 means the stack could not even
keep up with F, so the machine, not the pacing, set the speed). Target (issue 14): within 2 %
at F = 1, 5 % at F = 5. Measures; asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from quadsil import supervise

REPO = Path(__file__).resolve().parents[1]


def measure(factor: str, seconds: float) -> dict:
    ports = {k: supervise.free_port() for k in ("plant", "gcs", "vgcs")}
    zenoh = supervise.free_port(socket.SOCK_STREAM)
    with tempfile.TemporaryDirectory() as tmp:
        logs = Path(tmp) / "logs"
        gs = supervise.spawn(
            [sys.executable, "-m", "groundstation", "--timeout", "120", "sitl",
             "--speed-factor", factor, "--plant-port", str(ports["plant"]),
             "--gcs-port", str(ports["gcs"]), "--vehicle-gcs-port", str(ports["vgcs"]),
             "--zenoh-port", str(zenoh), "--api-port", "0", "--log-dir", str(logs)],
            cwd=REPO, env=supervise.python_env(COLUMNS="200"), stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        try:
            assert gs.stdout is not None
            for line in gs.stdout:
                if "Ctrl-C stops" in line:
                    break
            else:
                raise RuntimeError(f"gs sitl did not start:\n{supervise.finish(gs)}")
            link = mavutil.mavlink_connection(f"udpin:127.0.0.1:{ports['gcs']}", dialect="common")
            first = last = None
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                m = link.recv_match(type="ATTITUDE", blocking=True, timeout=1.0)
                if m is not None:
                    last = (time.monotonic(), m.time_boot_ms * 1e-3)
                    first = first or last
            link.close()
        finally:
            gs.send_signal(signal.SIGINT)
            supervise.finish(gs, 30.0, signal.SIGINT)
        stats = {}
        for line in (logs / "simplant.log").read_text().splitlines():
            if line.startswith("simplant: stats "):
                stats = json.loads(line[len("simplant: stats ") :])
    if first is None or last is None or last[0] <= first[0]:
        raise RuntimeError("no ATTITUDE stream on the GCS port")
    wall, sim = last[0] - first[0], last[1] - first[1]
    f = float("inf") if factor == "max" else float(factor)
    return {
        "speed_factor": factor,
        "wall_s": round(wall, 3),
        "sim_s": round(sim, 3),
        "sim_per_wall": round(sim / wall, 4),
        "ratio_to_factor": round(sim / wall / f, 4) if f != float("inf") else None,
        "paced_sleep_s": stats.get("paced_sleep_s"),
        "stepping_wall_s": stats.get("stepping_wall_s"),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--factors", nargs="+", default=["1", "5"])
    ap.add_argument("--seconds", type=float, default=30.0, help="wall seconds per factor")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    rows = [measure(f, a.seconds) for f in a.factors]
    load = os.getloadavg()[0]
    if a.json:
        print(json.dumps({"load_1min": load, "runs": rows}))
        return 0
    print(f"gs sitl --speed-factor F, {a.seconds:g} s of wall time each (load {load:.1f})")
    for r in rows:
        q = r["ratio_to_factor"]
        err = "" if q is None else f" ({100 * (q - 1):+.2f} %)"
        print(f"  F = {r['speed_factor']:>4}: {r['sim_s']:8.3f} sim s / {r['wall_s']:7.3f} wall s "
              f"= {r['sim_per_wall']:.4f}x{err}; plant slept {r['paced_sleep_s']} s")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
