"""`gs sitl`: start `simplant` and `autopilot` as two child processes, like PX4's
`make px4_sitl` or ArduPilot's sim_vehicle.py, and stop both cleanly.

The children are separate programs found on this Python (`python -m simplant`,
`python -m autopilot`); gs never imports them. Their output goes to log files. Each child
runs in its own session, so gs decides the shutdown order: autopilot first (SIGINT, then
SIGKILL after a bounded wait), then the plant.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from quadsil import wire


@dataclass
class SitlConfig:
    lockstep: bool = True
    scenario: str | None = "hover"  # name or TOML path; hover: on the ground, ground plane on
    vehicle: str | None = None  # name or TOML path (simplant --vehicle)
    params: str | None = None  # autopilot parameter TOML
    seed: int | None = None
    ideal: bool = False
    sysid: int = 1
    plant_port: int = wire.PLANT_PORT
    gcs_port: int = wire.GCS_PORT  # where the autopilot sends (gs listens: udpin)
    api_port: int | None = wire.API_PORT  # None: no API link
    # the autopilot's own GCS port, answering any client (PX4 SITL: 18570 + instance);
    # None = 18570 + sysid - 1
    gcs_bind_port: int | None = None
    api_bind_port: int | None = None  # the autopilot's own API port; None = its default
    zenoh_port: int = 7447
    controller: str | None = None
    estimator: str | None = None
    log_dir: Path = field(default_factory=lambda: Path("runs/sitl"))
    python: str = sys.executable

    @property
    def gcs_listen_url(self) -> str:
        return f"udpin:127.0.0.1:{self.gcs_port}"

    @property
    def vehicle_gcs_port(self) -> int:
        return self.gcs_bind_port or 18570 + self.sysid - 1

    @property
    def zenoh_endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.zenoh_port}"

    def simplant_args(self) -> list[str]:
        a = ["-m", "simplant", "--link", f"udpin:127.0.0.1:{self.plant_port}"]
        if not self.lockstep:
            a.append("--realtime")
        if self.scenario:
            a += ["--scenario", self.scenario]
        if self.vehicle:
            a += ["--vehicle", self.vehicle]
        if self.seed is not None:
            a += ["--seed", str(self.seed)]
        if self.ideal:
            a.append("--ideal")
        return a

    def autopilot_args(self) -> list[str]:
        api = "none" if self.api_port is None else f"udpout:127.0.0.1:{self.api_port}"
        a = [
            "-m", "autopilot",
            "--plant", f"udpout:127.0.0.1:{self.plant_port}",
            "--gcs", f"udpout:127.0.0.1:{self.gcs_port}",
            "--api", api,
            "--sysid", str(self.sysid),
            "--zenoh-listen", self.zenoh_endpoint,
        ]  # fmt: skip
        flags = autopilot_flags(self.python)
        if "--gcs-bind" in flags:
            a += ["--gcs-bind", f"127.0.0.1:{self.vehicle_gcs_port}"]
        if "--api-bind" in flags and self.api_bind_port is not None:
            a += ["--api-bind", f"127.0.0.1:{self.api_bind_port}"]
        if not self.lockstep:
            a.append("--realtime")
        if self.params:
            a += ["--params", self.params]
        if self.controller:
            a += ["--controller", self.controller]
        if self.estimator:
            a += ["--estimator", self.estimator]
        return a


_FLAGS: dict[str, set[str]] = {}


def autopilot_flags(python: str) -> set[str]:
    """The options this autopilot accepts (from its --help), so the launcher works with the
    versions before and after an option was added."""
    if python not in _FLAGS:
        try:
            r = subprocess.run(
                [python, "-m", "autopilot", "--help"],
                capture_output=True,
                text=True,
                timeout=30,
            )
            _FLAGS[python] = set(re.findall(r"--[a-z][a-z0-9-]*", r.stdout))
        except (OSError, subprocess.TimeoutExpired):
            _FLAGS[python] = set()
    return _FLAGS[python]


class Child:
    def __init__(self, name: str, args: list[str], python: str, log_path: Path) -> None:
        self.name = name
        self.log_path = log_path
        self._log = open(log_path, "w")  # noqa: SIM115 (closed in stop())
        env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
        self.p = subprocess.Popen(
            [python, *args],
            stdout=self._log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
            start_new_session=True,
        )

    def alive(self) -> bool:
        return self.p.poll() is None

    def stop(self, timeout_s: float = 10.0) -> int:
        if self.p.poll() is None:
            try:
                self.p.send_signal(signal.SIGINT)
                self.p.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(5)
        self._log.close()
        return self.p.returncode

    def tail(self, n: int = 15) -> str:
        try:
            return "\n".join(self.log_path.read_text().splitlines()[-n:])
        except OSError:
            return ""


class Sitl:
    """Both processes; use as a context manager (stops both on exit, whatever happened)."""

    def __init__(self, cfg: SitlConfig) -> None:
        self.cfg = cfg
        self.children: list[Child] = []

    def start(self) -> Sitl:
        self.cfg.log_dir.mkdir(parents=True, exist_ok=True)
        plant = Child(
            "simplant",
            self.cfg.simplant_args(),
            self.cfg.python,
            self.cfg.log_dir / "simplant.log",
        )
        self.children.append(plant)
        time.sleep(0.3)  # the plant's socket is bound before the autopilot's first datagram
        ap = Child(
            "autopilot",
            self.cfg.autopilot_args(),
            self.cfg.python,
            self.cfg.log_dir / "autopilot.log",
        )
        self.children.append(ap)
        return self

    def dead(self) -> Child | None:
        for c in self.children:
            if not c.alive():
                return c
        return None

    def stop(self) -> dict[str, int]:
        codes = {}
        for c in reversed(self.children):  # autopilot first, then the plant
            codes[c.name] = c.stop()
        self.children = []
        return codes

    def __enter__(self) -> Sitl:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def endpoints(self) -> dict[str, str]:
        c = self.cfg
        out = {
            "gcs (gs --link)": c.gcs_listen_url,
            "vehicle gcs port (2nd gs)": f"udpout:127.0.0.1:{c.vehicle_gcs_port}",
            "zenoh (gs --zenoh-connect)": c.zenoh_endpoint,
            "plant (HIL)": f"udp 127.0.0.1:{c.plant_port}",
        }
        if c.api_port is not None:
            out["api (MAVSDK)"] = f"udpin:127.0.0.1:{c.api_port}"
        out["logs"] = str(c.log_dir)
        return out
