"""`gs demo`: the one-command demo.

The demo: start the SIL stack on free loopback ports, record, arm, take off to 8 m, fly the
paper's trajectory from that hover (it descends 6 m in 20 s), then a second trajectory
(circle by default), land, stop everything, plot, and print a results table and the run
folder. Every step has a deadline; any failure stops both processes and exits 1.
"""

from __future__ import annotations

import json
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path

from rich.console import Console

from groundstation import commands
from groundstation.link import GsError, VehicleLink
from groundstation.ready import wait_ready
from groundstation.record import Recorder, TelemetrySubscriber
from groundstation.sitl import Sitl, SitlConfig
from quadsil import supervise
from quadsil.supervise import free_port

# The paper's disturbances and uncertainties (scenarios/paper.toml), but starting at rest on the
# ground at home with the ground plane on, so the flight can take off, hover and land; the
# hover scenario's light sensor noise.
PAPER_GROUND_SCENARIO = """\
name = "paper-ground"
description = "gs demo: the paper's D_t, D_tau and uncertainties; ground start at home"
duration_s = 120.0

[initial]
position_m = [0.0, 0.0, 0.0]

[ground]
enabled = true

[uncertainty]
enabled = true
k_d = [0.01, 0.01, 0.01]
k_eta = [0.012, 0.012, 0.012]

[disturbance]
model = "paper"
force_amplitude_mps2 = [1.0, 1.0, 1.0]
torque_amplitude_radps2 = [4.0, 4.0, 4.0]
omega_radps = 1.0
phase_rad = 0.0

[sensors]
accel_noise_mps2 = 0.02
gyro_noise_radps = 0.002
mag_noise_gauss = 0.001
baro_noise_hpa = 0.005
gps_horizontal_noise_m = 0.1
gps_vertical_noise_m = 0.15
gps_velocity_noise_mps = 0.02
"""


@dataclass
class DemoConfig:
    out_dir: Path = field(default_factory=lambda: Path("runs/demo"))
    second: str = "circle"
    takeoff_alt_m: float = 8.0
    realtime: bool = False
    speed_factor: str = "max"  # lockstep unpaced: the demo's flight is over in ~1 min
    scenario: str = "paper-ground"  # built in (above), or a simplant scenario name / TOML
    seed: int = 1


def run_demo(cfg: DemoConfig, console: Console, timeout_s: float = 60.0) -> dict:
    """The demo in cfg.out_dir, refused if a running demo holds that folder; SIGTERM and
    SIGHUP stop it as Ctrl-C does (children stopped, KeyboardInterrupt raised)."""
    lock = supervise.RunLock(cfg.out_dir)
    why = lock.acquire()
    if why is not None:
        raise GsError(why)
    try:
        with supervise.parent_signals_as_interrupt():
            return _run_demo(cfg, console, timeout_s)
    finally:
        lock.release()


def _run_demo(cfg: DemoConfig, console: Console, timeout_s: float) -> dict:
    from groundstation import plot as plot_mod

    out = cfg.out_dir
    out.mkdir(parents=True, exist_ok=True)
    scenario = cfg.scenario
    if scenario == "paper-ground":
        scenario = str((out / "scenario.toml").resolve())
        Path(scenario).write_text(PAPER_GROUND_SCENARIO)
    scfg = SitlConfig(
        lockstep=not cfg.realtime,
        speed_factor=cfg.speed_factor,
        scenario=scenario,
        seed=cfg.seed,
        plant_port=free_port(),
        gcs_port=free_port(),
        api_port=None,
        gcs_bind_port=free_port(),
        api_bind_port=free_port(),
        zenoh_port=free_port(socket.SOCK_STREAM),
        log_dir=out / "logs",
    )
    rec = Recorder(out / "flight")
    steps: list[dict] = []
    t_start = time.monotonic()

    def step(name: str) -> None:
        steps.append({"step": name, "wall_s": round(time.monotonic() - t_start, 2)})
        console.print(f"[bold cyan]demo:[/] {name}")

    sitl = Sitl(scfg)
    lk = sub = None
    try:
        step("starting simplant + autopilot")
        sitl.start()
        lk = VehicleLink(scfg.gcs_listen_url, scfg.sysid, timeout_s, fallback=False, quiet=True)
        lk.listeners.append(rec.on_mavlink)
        try:
            sub = TelemetrySubscriber(scfg.sysid, connect=[scfg.zenoh_endpoint],
                                      callback=rec.on_sample)  # fmt: skip
        except Exception as e:
            raise GsError(f"cannot open zenoh session: {e}") from None
        wait_ready(sitl, timeout_s, lk)
        step("arming")
        commands.arm(lk, wait_s=timeout_s)
        step(f"taking off to {cfg.takeoff_alt_m:g} m")
        commands.takeoff(lk, cfg.takeoff_alt_m)
        commands.wait_takeoff_done(lk, 120.0)
        lk.drain(2.0)  # settle in the hover: the paper trajectory starts from rest
        for name in ("paper", cfg.second):
            step(f"trajectory {name}")
            rec.mark(f"trajectory {name}")
            commands.start_trajectory(lk, commands.TrajectoryRequest(name))
            last = [-1]

            def show(p: float, last=last, name=name) -> None:
                if int(p * 10) > last[0]:
                    last[0] = int(p * 10)
                    console.print(f"  {name}: {int(p * 100):3d} %")

            commands.wait_trajectory(lk, 300.0, show)
            lk.drain(1.0)
        step("landing")
        commands.land(lk)
        commands.wait_disarmed(lk, 120.0)
        step("landed and disarmed")
    finally:
        if sub is not None:
            sub.close()
        if lk is not None:
            lk.close()
        codes = sitl.stop()
        rec.close()
    step("plotting")
    res = plot_mod.plot_log(out / "flight.telemetry.jsonl", out)
    summary = {
        "run_folder": str(out.resolve()),
        "tlog": str(rec.tlog_path),
        "telemetry": str(rec.jsonl_path),
        "figures": [str(p) for p in res.figures],
        "metrics": str(res.metrics_path),
        "steps": steps,
        "exit_codes": codes,
        "mavlink_messages": rec.messages,
        "telemetry_samples": rec.samples,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    console.print(plot_mod.metrics_table(res.metrics))
    console.print(f"run folder: {out.resolve()}")
    for p in res.figures:
        console.print(f"  {p}")
    return summary
