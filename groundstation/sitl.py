"""`gs sitl`: start `simplant` and `autopilot` as two child processes, like PX4's
`make px4_sitl` or ArduPilot's sim_vehicle.py, and stop both cleanly.

The children are separate programs found on this Python (`python -m simplant`,
`python -m autopilot`); gs never imports them. Their output goes to log files. Each child
runs in its own process group and dies with gs (quadsil.supervise), so gs decides the
shutdown order: autopilot first (SIGTERM, then SIGKILL after a bounded wait), then the
plant; SIGINT, SIGTERM and SIGHUP of gs stop both, and a gs killed with -9 takes them along.
Before anything starts, a port the children would bind that is taken, or a log folder held
by a running stack (its `.lock`), is refused: a second `gs sitl` never clobbers the first.

Several vehicles (`gs sitl --vehicles N`, `Fleet`): N such pairs with PX4 SITL's instance
offsets (`SitlConfig.instance(i)`): plant port, API port, the autopilot's own GCS and API
ports and zenoh port + i, sysid + i, seed + i, logs in <log-dir>/<i>/; every autopilot sends
its GCS traffic to the one port (14550), as PX4's instances do. Every plant starts at home
(the scenario's initial position): each pair is its own simulated world, so the vehicles
cannot touch; a formation puts them apart with the trajectory's origin (`gs formation`).

Over 400 lines: the single-vehicle stack and the fleet share the configuration, the port
checks and the serve loop; the PX4 variant lives in sitl_px4.py.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Self

from groundstation.link import GsError
from quadsil import supervise, wire


@dataclass
class SitlConfig:
    lockstep: bool = True
    # simplant --speed-factor (PX4_SIM_SPEED_FACTOR): lockstep held to F x real time; "max"
    # = unpaced (tests, benchmarks); 1 for an interactive session, as PX4 SITL
    speed_factor: str = "1"
    scenario: str | None = "hover"  # name or TOML path; hover: on the ground, ground plane on
    vehicle: str | None = None  # name or TOML path (simplant --vehicle)
    params: str | None = None  # autopilot parameter TOML
    seed: int | None = None
    ideal: bool = False
    sysid: int = 1
    plant_port: int = wire.PLANT_PORT
    gcs_port: int = wire.GCS_PORT  # where the autopilot sends (gs listens: udpin)
    # the autopilot's GCS link when not UDP to gcs_port: tcpin:HOST:PORT (it serves, gs
    # connects with tcp:), serial:/dev/ttyX:BAUD (a radio; gs on the line's other end)
    gcs_link: str | None = None
    api_port: int | None = wire.API_PORT  # None: no API link
    # the autopilot's own GCS port, answering any client (PX4 SITL: 18570 + instance);
    # None = 18570 + sysid - 1
    gcs_bind_port: int | None = None
    api_bind_port: int | None = None  # the autopilot's own API port; None = its default
    zenoh_port: int = wire.ZENOH_PORT
    controller: str | None = None
    estimator: str | None = None
    log_dir: Path = field(default_factory=lambda: Path("runs/sitl"))
    # the autopilot's ULog of every armed flight in <log_dir>/log (PX4 SITL's log/ folder),
    # served over FTP and LOG_REQUEST_* (gs log list/download); `gs sitl` turns it on, a
    # config built by a test or a benchmark does not pay for it unless it asks
    flight_log: bool = False
    python: str = sys.executable

    @property
    def flight_log_dir(self) -> Path | None:
        return self.log_dir / "log" if self.flight_log else None

    @property
    def mode_text(self) -> str:
        if not self.lockstep:
            return "real time"
        return f"lockstep, speed factor {self.speed_factor}"

    @property
    def gcs_listen_url(self) -> str:
        """What gs passes as --link to reach the autopilot's GCS link (serial: its device;
        gs opens the line's other end)."""
        g = self.gcs_link
        if g is None:
            return f"udpin:127.0.0.1:{self.gcs_port}"
        if g.startswith("tcpin:"):
            return "tcp:" + g[len("tcpin:") :]
        if g.startswith("tcp:"):  # the autopilot connects: gs serves
            return "tcpin:" + g[len("tcp:") :]
        return g

    @property
    def ready_url(self) -> str:
        """Where the launcher hears the autopilot's heartbeat: the GCS link when the launcher
        can be its peer (UDP, the TCP server), else the API link (a serial line's other end
        is the operator's)."""
        if self.gcs_link is None or self.gcs_link.startswith("tcpin:"):
            return self.gcs_listen_url
        if self.api_port is None:
            raise GsError(f"--gcs {self.gcs_link}: the launcher needs the API link to see the "
                          "autopilot ready (give --api-port)")  # fmt: skip
        return f"udpin:127.0.0.1:{self.api_port}"

    @property
    def vehicle_gcs_port(self) -> int:
        return self.gcs_bind_port or wire.GCS_BIND_PORT + self.sysid - 1

    @property
    def zenoh_endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.zenoh_port}"

    def instance(self, i: int) -> SitlConfig:
        """Vehicle i (0-based) of a fleet: every port and the sysid + i (PX4 SITL's layout),
        the same GCS port for all, its own seed and log folder <log-dir>/<i>/."""

        def plus(v: int | None) -> int | None:
            return None if v is None else v + i

        return replace(
            self,
            sysid=self.sysid + i,
            plant_port=self.plant_port + i,
            api_port=plus(self.api_port),
            gcs_bind_port=plus(self.gcs_bind_port),
            # the autopilot's API bind defaults to 14580 without --instance: spread it too
            api_bind_port=(self.api_bind_port or wire.API_BIND_PORT) + i if self.api_port else None,
            zenoh_port=self.zenoh_port + i,
            seed=(self.seed or 0) + i,
            log_dir=self.log_dir / str(i),
        )

    def simplant_args(self) -> list[str]:
        a = ["-m", "simplant", "--link", f"udpin:127.0.0.1:{self.plant_port}"]
        if not self.lockstep:
            a.append("--realtime")
        else:
            a += ["--speed-factor", self.speed_factor]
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
            "--gcs", self.gcs_link or f"udpout:127.0.0.1:{self.gcs_port}",
            "--api", api,
            "--sysid", str(self.sysid),
            "--zenoh-listen", self.zenoh_endpoint,
        ]  # fmt: skip
        flags = autopilot_flags(self.python)
        if "--gcs-bind" in flags and self.gcs_link is None:  # a stream link binds nothing more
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
        if self.flight_log_dir is not None and "--log-dir" in flags:
            a += ["--log-dir", str(self.flight_log_dir)]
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
    """`python <args>` with its output in log_path, supervised (quadsil.supervise)."""

    def __init__(self, name: str, args: list[str], python: str, log_path: Path) -> None:
        self.name = name
        self.log_path = log_path
        self._log = open(log_path, "w")  # noqa: SIM115 (closed in stop())
        self.p = supervise.spawn(
            [python, *args],
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=supervise.python_env(),
        )

    def alive(self) -> bool:
        return self.p.poll() is None

    def stop(self, timeout_s: float = 10.0) -> int:
        code = supervise.stop(self.p, timeout_s)
        self._log.close()
        return code

    def tail(self, n: int = 15) -> str:
        try:
            return "\n".join(self.log_path.read_text().splitlines()[-n:])
        except OSError:
            return ""


class SitlBusy(GsError):
    """The stack cannot start: a port or the log folder is in use (says which)."""


class ChildStack:
    """Children started in order under one run folder's lock, stopped in reverse order
    (the autopilot before its plant); a context manager that stops them whatever happened.
    Subclasses say what they bind (`ports`) and how they start (`start`)."""

    def __init__(self, log_dir: Path) -> None:
        self.children: list[Child] = []
        self._lock = supervise.RunLock(log_dir)

    def start(self) -> Self:
        raise NotImplementedError

    def dead(self) -> Child | None:
        """The first child that has exited, if any."""
        return next((c for c in self.children if not c.alive()), None)

    def stop(self) -> dict[str, int]:
        """Stop every child, last started first; their exit codes by name."""
        codes = {}
        for c in reversed(self.children):
            codes[c.name] = c.stop()
        self.children = []
        self._lock.release()
        return codes

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


class Sitl(ChildStack):
    """Both processes; use as a context manager (stops both on exit, whatever happened)."""

    def __init__(self, cfg: SitlConfig) -> None:
        super().__init__(cfg.log_dir)
        self.cfg = cfg

    def ports(self) -> list[supervise.Port]:
        """The loopback ports the children bind (the GCS port is the ground station's)."""
        c = self.cfg
        out = [
            supervise.Port("udp", c.plant_port, "simplant HIL"),
            supervise.Port("tcp", c.zenoh_port, "autopilot zenoh"),
        ]
        if c.gcs_link is None:
            out.insert(1, supervise.Port("udp", c.vehicle_gcs_port, "autopilot GCS"))
        elif c.gcs_link.startswith("tcpin:"):
            port = c.gcs_link.rpartition(":")[2]
            if port.isdigit():  # else the autopilot names the bad URL itself
                out.insert(1, supervise.Port("tcp", int(port), "autopilot GCS (TCP server)"))
        if c.api_port is not None:
            api = c.api_bind_port or wire.API_BIND_PORT
            out.append(supervise.Port("udp", api, "autopilot API"))
        return out

    def start(self) -> Sitl:
        """Refuse a held log folder or a taken port (SitlBusy), then start both children."""
        why = self._lock.claim(self.ports())
        if why is not None:
            raise SitlBusy(why)
        try:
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
        except BaseException:
            self.stop()
            raise
        return self

    def endpoints(self) -> dict[str, str]:
        c = self.cfg
        gcs = c.gcs_listen_url
        if c.gcs_link is not None and c.gcs_link.startswith("serial:"):
            gcs = f"the other end of {c.gcs_link} (gs --link serial:<that device>:<baud>)"
        out = {"gcs (gs --link)": gcs}
        if c.gcs_link is None:
            out["vehicle gcs port (2nd gs)"] = f"udpout:127.0.0.1:{c.vehicle_gcs_port}"
        out |= {
            "zenoh (gs --zenoh-connect)": c.zenoh_endpoint,
            "plant (HIL)": f"udp 127.0.0.1:{c.plant_port}",
        }
        if c.api_port is not None:
            out["api (MAVSDK)"] = f"udpin:127.0.0.1:{c.api_port}"
        out["logs"] = str(c.log_dir)
        if c.flight_log_dir is not None:
            out["flight logs (gs log list)"] = str(c.flight_log_dir)
        return out


class Fleet:
    """N `Sitl` stacks (`SitlConfig.instance(i)`); a context manager that stops them all."""

    def __init__(self, cfg: SitlConfig, vehicles: int) -> None:
        if vehicles < 1:
            raise ValueError("a fleet has at least one vehicle")
        self.cfg = cfg
        self.stacks = [Sitl(cfg.instance(i)) for i in range(vehicles)]

    @property
    def sysids(self) -> list[int]:
        return [s.cfg.sysid for s in self.stacks]

    @property
    def zenoh_endpoints(self) -> list[str]:
        return [s.cfg.zenoh_endpoint for s in self.stacks]

    def start(self) -> Fleet:
        try:
            for s in self.stacks:
                s.start()
        except BaseException:
            self.stop()
            raise
        return self

    def dead(self) -> tuple[int, Child] | None:
        for s in self.stacks:
            c = s.dead()
            if c is not None:
                return s.cfg.sysid, c
        return None

    def stop(self) -> dict[int, dict[str, int]]:
        """Every autopilot first (so none is left without its plant mid-step), then plants."""
        codes: dict[int, dict[str, int]] = {s.cfg.sysid: {} for s in self.stacks}
        for stack in self.stacks:
            for c in [c for c in stack.children if c.name == "autopilot"]:
                codes[stack.cfg.sysid][c.name] = c.stop()
        for stack in self.stacks:
            codes[stack.cfg.sysid].update(stack.stop())
        return codes

    def __enter__(self) -> Fleet:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def watch_command(self) -> str:
        eps = " ".join(f"--zenoh-connect {e}" for e in self.zenoh_endpoints)
        return f"gs {eps} watch"

    def rows(self) -> list[dict[str, str]]:
        """The endpoints of each vehicle, one dict a vehicle (the printed table)."""
        out = []
        for s in self.stacks:
            c = s.cfg
            out.append({
                "sysid": str(c.sysid),
                "plant udp": str(c.plant_port),
                "vehicle gcs (udpout)": str(c.vehicle_gcs_port),
                "api (udpin)": "-" if c.api_port is None else str(c.api_port),
                "zenoh": c.zenoh_endpoint,
                "logs": str(c.log_dir),
            })  # fmt: skip
        return out


def wait_fleet_ready(fleet: Fleet, timeout_s: float) -> None:
    """Every vehicle's heartbeat on the one GCS port, then each estimator healthy (zenoh);
    a dead child fails at once with its log's tail."""
    from groundstation.formation import FleetLink
    from groundstation.link import NoVehicle
    from groundstation.ready import wait_healthy

    def check_dead() -> None:
        d = fleet.dead()
        if d is not None:
            sysid, c = d
            raise GsError(f"vehicle {sysid}: {c.name} exited with {c.p.returncode}:\n{c.tail()}")

    end = time.monotonic() + timeout_s
    lk = FleetLink(fleet.cfg.gcs_listen_url, timeout_s, fallback=False, quiet=True)
    try:
        while time.monotonic() < end:
            check_dead()
            missing = lk.wait_vehicles(fleet.sysids, min(0.5, end - time.monotonic()))
            if not missing:
                break
        else:
            raise NoVehicle(
                f"no heartbeat from vehicle(s) {missing} within {timeout_s:g} s "
                f"on {fleet.cfg.gcs_listen_url}"
            )
    finally:
        lk.close()
    for s in fleet.stacks:
        check_dead()
        wait_healthy(s.cfg, max(1.0, end - time.monotonic()))


def run_fleet(cfg: SitlConfig, vehicles: int, ready_timeout_s: float,
              duration_s: float | None, console) -> dict[int, dict[str, int]]:  # fmt: skip
    """`gs sitl --vehicles N`: start, wait until all are ready, print the table, run until
    Ctrl-C / SIGTERM / duration_s, stop all."""
    from rich.table import Table

    fleet = Fleet(cfg, vehicles)
    # SIGTERM/SIGHUP as Ctrl-C from the first child on: the children run in process groups
    # of their own, so the `finally` below must run
    with supervise.parent_signals_as_interrupt():
        try:
            fleet.start()
            console.print(
                f"starting {vehicles} x simplant + autopilot ({cfg.mode_text}), "
                f"logs in {cfg.log_dir}/<i>"
            )
            wait_fleet_ready(fleet, ready_timeout_s)
            rows = fleet.rows()
            t = Table(title=f"SIL fleet ready: {vehicles} vehicles, GCS traffic to "
                      f"{cfg.gcs_listen_url} (gs --link)")  # fmt: skip
            for k in rows[0]:
                t.add_column(k)
            for r in rows:
                t.add_row(*r.values())
            console.print(t)
            console.print(f"watch all: {fleet.watch_command()}")
            console.print("Ctrl-C stops every process.")
            end = math.inf if duration_s is None else time.monotonic() + duration_s
            while time.monotonic() < end:
                d = fleet.dead()
                if d is not None:
                    raise GsError(f"vehicle {d[0]}: {d[1].name} exited with "
                                  f"{d[1].p.returncode}:\n{d[1].tail()}")  # fmt: skip
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass
        finally:
            codes = fleet.stop()
    console.print(f"stopped: {codes}")
    return codes


def run_sitl(cfg: SitlConfig, ready_timeout_s: float, duration_s: float | None, console):
    """`gs sitl`: start, wait until ready, print the endpoints, run until Ctrl-C / SIGTERM /
    SIGHUP / duration_s (wall seconds), stop both; the exit codes."""
    from groundstation.ready import wait_ready

    sitl = Sitl(cfg)
    with supervise.parent_signals_as_interrupt():
        try:
            sitl.start()
            console.print(f"starting simplant + autopilot ({cfg.mode_text}), logs in {cfg.log_dir}")
            wait_ready(sitl, ready_timeout_s)
            serve(sitl, console, "SIL stack ready", duration_s)
        except KeyboardInterrupt:
            pass
        finally:
            codes = sitl.stop()
    console.print(f"stopped: {codes}")
    return codes


def serve(stack, console, title: str, duration_s: float | None) -> None:
    """The launcher's foreground: the endpoints table, then wait until duration_s (wall
    seconds; None: until interrupted); a child that exits fails it with its log's tail.
    `stack`: anything with `endpoints()` and `dead()` (Sitl, sitl_px4.Px4Sitl)."""
    from rich.table import Table

    t = Table(title=title, show_header=False)
    for k, v in stack.endpoints().items():
        t.add_row(k, v)
    console.print(t)
    console.print("Ctrl-C stops both processes.")
    end = math.inf if duration_s is None else time.monotonic() + duration_s
    while time.monotonic() < end:
        d = stack.dead()
        if d is not None:
            raise GsError(f"{d.name} exited with {d.p.returncode}:\n{d.tail()}")
        time.sleep(0.2)
