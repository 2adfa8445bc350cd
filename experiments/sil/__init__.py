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
from typing import Any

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
    vehicle: str | Path | None = None,
) -> SilRun:
    """Fly `scenario` for `duration_s` simulated seconds through both processes (lockstep).
    `vehicle`: the plant's vehicle file (None: the scenario's `vehicle` key, else the paper's).
    """
    env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
    pp = free_port(socket.SOCK_DGRAM)
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "plant.csv"
        plant_cmd = [
            sys.executable, "-m", "simplant", "--link", f"udpin:127.0.0.1:{pp}",
            "--scenario", scenario, "--seed", str(seed), "--rate", f"{rate_hz:g}",
            "--duration", f"{duration_s:g}", "--log", str(log), "--speed-factor", "max",
        ]  # fmt: skip
        if physics_rate_hz:
            plant_cmd += ["--physics-rate", f"{physics_rate_hz:g}"]
        if vehicle:
            plant_cmd += ["--vehicle", str(vehicle)]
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


def tracking_metrics(
    run: SilRun, reference: Any = None, thrust_max_n: float | None = None
) -> dict[str, Any]:
    """The comparison's metrics (experiments.metrics.flight_metrics) of a SIL run, against
    `reference` (a trajectory; None: the paper's). Thrust saturation through the processes is
    the fraction of steps with the applied thrust at `thrust_max_n` (the wire clamps before
    the plant sees a command, so "commanded above the limit" is not observable here)."""
    from experiments.metrics import flight_metrics

    t = run.t
    if reference is None:
        ref = paper_reference(t)
    else:
        ref = np.array([reference.sample(float(x)).position_m for x in t])
    euler = np.column_stack([run.log["phi_rad"], run.log["theta_rad"], run.log["psi_rad"]])
    at_limit = None
    if thrust_max_n is not None:
        at_limit = run.log["u1_app"] >= thrust_max_n * (1.0 - 1e-6)
    out = flight_metrics(t, run.position, ref, euler, at_limit)
    out["final_position_error_m"] = float(np.linalg.norm(run.position[-1] - ref[-1]))
    out["max_applied_thrust_n"] = float(np.max(run.log["u1_app"]))
    out["speed_factor"] = run.speed_factor()
    return out


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def scenario_params(
    folder: Path,
    scenario: str = "paper",
    vehicle: str | None = None,
    estimator: str = "truth",
    rate_hz: float = 1000.0,
    limits: tuple[float, float] | None = None,
) -> tuple[Path, Any, Any]:
    """Write the autopilot's parameter and gains files for a scenario into `folder`:
    autostart of the scenario's [reference] in the plant's frame and time, the estimator,
    and the autopilot's limits set to the vehicle's full scale (as an operator sets QS_U1_MAX,
    QS_MOM_MAX), or to `limits` (thrust N, moment) when given. (params path, trajectory,
    vehicle params)."""
    from experiments.closed_loop import scenario_reference
    from simplant.config import load_scenario, vehicle_for

    sc = load_scenario(scenario)
    veh = vehicle_for(sc, vehicle, scenario)
    traj = scenario_reference(sc, str(scenario))
    thrust, moment = limits if limits is not None else (veh.thrust_max_n, veh.moment_max)
    gains = folder / "gains_limits.toml"
    gains.write_text(
        "# the paper's gains (gains.toml defaults) with the vehicle's limits\n[limits]\n"
        f"thrust_max_n = {thrust!r}\nmoment_max = {moment!r}\n"
    )
    lines = [
        f"[loop]\nrate_hz = {float(rate_hz)!r}\n",
        f'[estimator]\nname = "{estimator}"\n'
        f"params = {json.dumps(str(HERE / 'estimator_paper.toml'))}\n",
        f"[controller]\nparams = {json.dumps(str(gains))}\n",
        f"[flight]\nautostart_trajectory = {json.dumps(sc.reference.trajectory)}\n",
    ]
    if sc.reference.params:
        lines.append(
            "[flight.autostart_params]\n"
            + "".join(f"{k} = {_toml_value(v)}\n" for k, v in sc.reference.params.items())
        )
    params = folder / "autopilot.toml"
    params.write_text("\n".join(lines))
    return params, traj, veh


def run_scenario_sil(
    scenario: str = "paper",
    vehicle: str | None = None,
    controller: str = "ft",
    estimator: str = "truth",
    rate_hz: float = 1000.0,
    seed: int = 0,
    duration_s: float | None = None,
    limits: tuple[float, float] | None = None,
    timeout_s: float = 300.0,
    extra_autopilot: list[str] | None = None,
) -> tuple[SilRun, dict[str, Any]]:
    """A scenario file through the processes, with its vehicle and reference: (run, metrics).
    `extra_autopilot`: more autopilot options (`--mixer VEHICLE_TOML`)."""
    from simplant.config import load_scenario

    dur = duration_s if duration_s is not None else load_scenario(scenario).duration_s
    with tempfile.TemporaryDirectory() as tmp:
        params, traj, veh = scenario_params(
            Path(tmp), scenario, vehicle, estimator, rate_hz, limits
        )
        run = run_sil(
            scenario=scenario,
            params=params,
            duration_s=dur,
            rate_hz=rate_hz,
            seed=seed,
            controller=controller,
            vehicle=vehicle,
            timeout_s=timeout_s,
            extra_autopilot=extra_autopilot,
        )
    return run, tracking_metrics(run, traj, veh.thrust_max_n)
