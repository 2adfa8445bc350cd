"""Closed loop through the real processes: `simplant` and `autopilot` over UDP in lockstep.

`run_sil()` starts both programs as child processes (loopback, free ports), lets the plant run
for `duration_s` of simulated time, stops both, and returns the plant's log (true state and
applied inputs at every step) with the wall time it took. This is the counterpart of
`experiments.closed_loop` (one process), so the two can be compared number for number.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from quadsil import supervise
from quadsil.supervise import free_port

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]


@dataclass
class SilRun:
    log: dict[str, np.ndarray]  # the plant's CSV columns
    wall_s: float
    plant_output: str
    autopilot_output: str

    @property
    def t(self) -> np.ndarray:
        return self.log["t_s"]

    @property
    def position(self) -> np.ndarray:
        return np.column_stack([self.log["x_m"], self.log["y_m"], self.log["z_m"]])

    def plant_stats(self) -> dict:
        """The plant's exit line `simplant: stats {json}`."""
        for line in self.plant_output.splitlines():
            if line.startswith("simplant: stats "):
                return json.loads(line[len("simplant: stats ") :])
        return {}

    def speed_factor(self) -> float:
        """Simulated seconds per wall second of stepping (start-up of the processes not
        counted: the plant measures from the first step to the last)."""
        wall = self.plant_stats().get("stepping_wall_s") or self.wall_s
        return float(self.t[-1]) / wall if wall > 0 else math.inf


def run_sil(
    scenario: str = "paper",
    params: str | Path | None = HERE / "paper_truth.toml",
    duration_s: float = 20.0,
    rate_hz: float = 1000.0,
    physics_rate_hz: float | None = None,
    seed: int = 0,
    controller: str | None = None,
    zenoh: bool = False,
    timeout_s: float = 300.0,
    extra_autopilot: list[str] | None = None,
) -> SilRun:
    """Fly `scenario` for `duration_s` simulated seconds through both processes (lockstep)."""
    env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
    pp = free_port(socket.SOCK_DGRAM)
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "plant.csv"
        plant_cmd = [
            sys.executable, "-m", "simplant", "--link", f"udpin:127.0.0.1:{pp}",
            "--scenario", scenario, "--seed", str(seed), "--rate", f"{rate_hz:g}",
            "--duration", f"{duration_s:g}", "--log", str(log),
        ]  # fmt: skip
        if physics_rate_hz:
            plant_cmd += ["--physics-rate", f"{physics_rate_hz:g}"]
        ap_cmd = [
            sys.executable, "-m", "autopilot", "--plant", f"udpout:127.0.0.1:{pp}",
            "--gcs", "none", "--api", "none", "--rate", f"{rate_hz:g}",
        ]  # fmt: skip
        if params:
            ap_cmd += ["--params", str(params)]
        if controller:
            ap_cmd += ["--controller", controller]
        if zenoh:
            ap_cmd += ["--zenoh-listen", f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"]
        else:
            ap_cmd += ["--no-zenoh"]
        ap_cmd += extra_autopilot or []
        t0 = time.monotonic()
        # supervised children: own process group, die with this process (quadsil.supervise)
        plant, ap = (
            supervise.spawn(
                cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
            )
            for cmd in (plant_cmd, ap_cmd)
        )
        try:
            plant_out, _ = plant.communicate(timeout=timeout_s)
            wall = time.monotonic() - t0
        finally:
            if plant.poll() is None:  # a deadlock: the timeout above
                plant_out = supervise.finish(plant, 0.0, signal.SIGKILL)
            ap_out = supervise.finish(ap, 10.0, signal.SIGINT)
        if plant.returncode != 0:
            raise RuntimeError(f"simplant exited {plant.returncode}:\n{plant_out}\n{ap_out}")
        with log.open() as f:
            rows = list(csv.DictReader(f))
    cols = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]} if rows else {}
    return SilRun(cols, wall, plant_out, ap_out)


def paper_reference(t: np.ndarray) -> np.ndarray:
    """The paper's xi_d(t) = [sin t, cos t, -0.3 t]."""
    return np.column_stack([np.sin(t), np.cos(t), -0.3 * t])


def tracking_metrics(run: SilRun) -> dict[str, float | None]:
    """The paper study's position metrics (experiments.metrics' definitions) of a SIL run."""
    t = run.t
    err = np.linalg.norm(run.position - paper_reference(t), axis=1)
    w = (t >= 5.0) & (t <= 20.0)
    w2 = (t >= 10.0) & (t <= 20.0)
    out: dict[str, float | None] = {
        "rms_position_error_m": float(np.sqrt(np.mean(err[w] ** 2))) if w.any() else None,
        "max_position_error_m": float(err[w2].max()) if w2.any() else None,
        "final_position_error_m": float(err[-1]),
    }
    outside = np.nonzero(err > 0.1)[0]
    out["settling_time_s"] = (
        float(t[0])
        if outside.size == 0
        else (float(t[outside[-1] + 1]) if outside[-1] + 1 < len(t) else None)
    )
    out["speed_factor"] = run.speed_factor()
    return out
