"""Three vehicles in lockstep on one machine, one ground-station port, a formation (issue 9).

`gs sitl --vehicles 3` starts three simplant + autopilot pairs with PX4 SITL's instance
offsets (plant, zenoh and vehicle GCS ports + i, sysid i + 1); all three send their GCS
traffic to the one port that `gs formation` listens on. The formation is the same circle for
everyone about a per-vehicle slot on a line along east. Every vehicle must track it as well as
a single vehicle does (truth against reference, from each autopilot's own zenoh telemetry),
and nothing may cross between stacks (sysids, zenoh keys, slots).
"""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import threading
import time

import pytest

from groundstation.record import TelemetrySubscriber
from tests.support.procs import ROOT, Proc, running, wait_for

pytestmark = pytest.mark.e2e

N = 3
SPACING_M = 3.0  # vehicles side by side along east: slots at -3, 0, +3 m
RADIUS_M, OMEGA, DURATION_S = 1.0, 0.6, 12.0
ALT_M = 2.5
ENV = {"COLUMNS": "200"}


def _free_run(kind: int, n: int) -> int:
    """A base port such that base .. base + n - 1 are all free (kind: SOCK_DGRAM/STREAM)."""
    for _ in range(100):
        with socket.socket(socket.AF_INET, kind) as s:
            s.bind(("127.0.0.1", 0))
            base = s.getsockname()[1]
        if base + n > 65535:
            continue
        socks = []
        try:
            for p in range(base, base + n):
                s = socket.socket(socket.AF_INET, kind)
                socks.append(s)
                s.bind(("127.0.0.1", p))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError(f"no {n} consecutive free ports")


class Track:
    """One vehicle's truth and reference samples (world ENU, m) keyed by autopilot time."""

    def __init__(self) -> None:
        self.truth: dict[float, list[float]] = {}
        self.ref: dict[float, tuple[str, list[float]]] = {}
        self.keys: set[str] = set()
        self.lock = threading.Lock()

    def on(self, key: str, doc: dict) -> None:
        t = round(float(doc.get("t_s", -1.0)), 4)
        with self.lock:
            self.keys.add(key)
            if key.endswith("/state") and doc.get("truth"):
                self.truth[t] = doc["truth"]["position_m"]
            elif key.endswith("/reference"):
                self.ref[t] = (doc.get("source", ""), doc["position_m"])

    def circle_pairs(self) -> list[tuple[float, list[float], list[float]]]:
        """(t, truth, reference) at the same autopilot instant while flying the circle."""
        with self.lock:
            return sorted(
                (t, self.truth[t], r)
                for t, (src, r) in self.ref.items()
                if src == "AUTO.TRAJECTORY" and t in self.truth  # the mode produced it
            )


def test_gs_sitl_three_vehicles_fly_a_formation(tmp_path) -> None:
    plant = _free_run(socket.SOCK_DGRAM, N)
    vgcs = _free_run(socket.SOCK_DGRAM, N)
    zen = _free_run(socket.SOCK_STREAM, N)
    gcs = _free_run(socket.SOCK_DGRAM, 1)
    # Ground truth, as the single-vehicle bound below. (Six lockstep processes on two loaded
    # cores can starve a pair for a second; in lockstep that pauses the simulation, it does
    # not trigger the sensor-loss failsafe.)
    params = tmp_path / "ap.toml"
    params.write_text('[estimator]\nname = "truth"\n')
    logs = tmp_path / "logs"
    sitl = Proc(["groundstation", "--timeout", "120", "sitl", "--speed-factor", "max",
                 "--vehicles", str(N),
                 "--plant-port", str(plant), "--gcs-port", str(gcs),
                 "--vehicle-gcs-port", str(vgcs), "--zenoh-port", str(zen), "--api-port", "0",
                 "--params", str(params), "--log-dir", str(logs)], "gs sitl", env=ENV)  # fmt: skip
    tracks = [Track() for _ in range(N)]
    subs: list[TelemetrySubscriber] = []
    with running(sitl):
        wait_for(lambda: "Ctrl-C stops every process." in sitl.output or not sitl.alive(),
                 150, "the fleet ready")  # fmt: skip
        assert "SIL fleet ready: 3 vehicles" in sitl.output, sitl.output
        for i in range(N):  # the printed table: vehicle i on base + i
            assert f"tcp/127.0.0.1:{zen + i}" in sitl.output and f"{plant + i}" in sitl.output
        try:
            for i, t in enumerate(tracks):
                subs.append(TelemetrySubscriber("*", connect=[f"tcp/127.0.0.1:{zen + i}"],
                                                callback=t.on))  # type: ignore[arg-type]  # fmt: skip
            watch = subprocess.run(
                [sys.executable, "-m", "groundstation",
                 *(a for i in range(N) for a in ("--zenoh-connect", f"tcp/127.0.0.1:{zen + i}")),
                 "watch", "--duration", "1.5", "--hz", "2"],
                cwd=ROOT, capture_output=True, text=True, timeout=60,
                env={**os.environ, **ENV, "MAVLINK20": "1"},
            )  # fmt: skip
            assert watch.returncode == 0, watch.stderr
            assert "3 vehicles" in watch.stdout, watch.stdout
            rows = [ln for ln in watch.stdout.splitlines() if "disarmed" in ln]
            assert {ln.split("│")[1].strip() for ln in rows} == {"1", "2", "3"}, watch.stdout
            t0 = time.monotonic()
            fm = subprocess.run(
                [sys.executable, "-m", "groundstation", "--link", f"udpin:127.0.0.1:{gcs}",
                 "--timeout", "30", "formation", "circle", "--vehicles", str(N),
                 "--spacing", str(SPACING_M), "--alt", str(ALT_M), "--size", str(RADIUS_M),
                 "--rate", str(OMEGA), "--duration", str(DURATION_S), "--wait"],
                cwd=ROOT, capture_output=True, text=True, timeout=240,
                env={**os.environ, **ENV, "MAVLINK20": "1"},
            )  # fmt: skip
            flown_s = time.monotonic() - t0
            assert fm.returncode == 0, fm.stdout + fm.stderr + _tails(logs)
            assert "formation circle started (3 vehicles" in fm.stdout
            assert "formation done" in fm.stdout
            assert all(f"vehicle {s}: done" in fm.stdout for s in (1, 2, 3)), fm.stdout
            time.sleep(0.5)
        finally:
            for s in subs:
                s.close()
    assert sitl.p.returncode == 0, sitl.output[-3000:]
    print(f"formation command: {flown_s:.1f} s wall")
    for i, t in enumerate(tracks):
        s = i + 1
        # zenoh keys and sysids apart: each endpoint carries its own vehicle only
        assert t.keys and all(k.startswith(f"quadsil/{s}/") for k in t.keys), (s, t.keys)
        pairs = t.circle_pairs()
        # 12 s of circle with the reference at 50 Hz: ~600 instants
        srcs = {src for src, _ in t.ref.values()}
        assert len(pairs) >= 300, f"vehicle {s}: {len(pairs)} paired samples, sources {srcs}"
        err = max(math.dist(p, r) for _, p, r in pairs)
        # on truth a single vehicle tracks a 1 m circle at 0.6 rad/s within a few cm
        assert err < 0.15, f"vehicle {s} tracking error {err:.3f} m"
        # and it flew its own slot: the references lie on the circle about east (s - 2) * 3
        # at the formation altitude (ENU: x east)
        east = (s - 2) * SPACING_M
        for _, _, r in pairs[-len(pairs) // 10 :]:  # the last 10 %: long after the lead-in
            assert math.hypot(r[0] - east, r[1]) == pytest.approx(RADIUS_M, abs=0.05), (s, r)
            assert r[2] == pytest.approx(ALT_M, abs=0.05), (s, r)
    # both children of each vehicle stopped cleanly, each in its own log folder
    for i in range(N):
        assert "simplant: stats" in (logs / str(i) / "simplant.log").read_text()
        ap = (logs / str(i) / "autopilot.log").read_text()
        assert f"autopilot: sysid {i + 1}," in ap and "autopilot: stopped" in ap


def _tails(logs) -> str:
    return "".join(f"\n--- {p}:\n" + "\n".join(p.read_text().splitlines()[-8:])
                   for p in sorted(logs.glob("*/*.log")))  # fmt: skip
