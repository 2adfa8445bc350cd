"""`gs sitl --autopilot px4`: simplant serving a real PX4 SITL (`none_iris`) instead of quadsil's
autopilot, both as child processes in one run folder, stopped together.

    simplant --px4 --instance I     TCP server on 4560+I, quad_x motors, 250 Hz, lockstep
    px4 -d -i I <peers>/px4/etc     PX4 (airframe 10016 none_iris), TCP client of 4560+I,
                                    PX4_PARAM_* from px4/quad_x.params (the vehicle's)

PX4 is found at $QUADSIL_PEERS or ../shared/peers beside the repository (`find_peers`). Its
MAVLink ports for instance I: GCS link 18570+I sending to 14550, API link 14580+I sending to
14540+I, sysid I+1 (PX4's layout; docs/px4.md). gs never imports simplant: the parameter file
is read here as plain NAME=value text. Stopping stops PX4 first, then the plant (each in its
own process group and dying with gs (quadsil.supervise); a taken port or a log folder held by a
running stack is refused before anything starts.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from groundstation.link import GsError
from groundstation.sitl import Child, SitlBusy
from quadsil import supervise

REPO_DIR = Path(__file__).resolve().parent.parent
PARAMS_FILE = REPO_DIR / "px4" / "quad_x.params"
PX4_MODEL = "none_iris"
READY_PATTERN = re.compile(r"Ready for takeoff", re.I)


class Px4Missing(GsError):
    """No PX4 SITL where it is looked for (the message names every place)."""


def peer_candidates() -> list[Path]:
    """Where PX4 is looked for, in order: $QUADSIL_PEERS, then ../shared/peers."""
    out = []
    env = os.environ.get("QUADSIL_PEERS")
    if env:
        out.append(Path(env))
    out.append(REPO_DIR.parent / "shared" / "peers")
    return out


def find_peers() -> Path:
    """The peers folder holding px4/bin/px4 and px4/etc, or Px4Missing naming both places."""
    tried = peer_candidates()
    for d in tried:
        if (d / "px4" / "bin" / "px4").is_file() and (d / "px4" / "etc").is_dir():
            return d
    env = os.environ.get("QUADSIL_PEERS")
    raise Px4Missing(
        "PX4 SITL not found: looked for px4/bin/px4 in $QUADSIL_PEERS "
        f"({env if env else 'not set'}) and in {REPO_DIR.parent / 'shared' / 'peers'}"
    )


def px4_executable(peers: Path, workdir: Path) -> Path:
    """The px4 binary to run, with its `px4-<command>` links next to it.

    PX4's rcS calls `px4-param` etc., which must be links to `px4` (busybox style). Where the
    peers folder holds them as plain files (a copy that flattened the links) or read-only
    ones, a private bin folder of links is made in `workdir/.bin`.
    """
    src = peers / "px4" / "bin"
    sample = src / "px4-param"
    if sample.is_symlink() or os.access(sample, os.X_OK):
        return src / "px4"
    dst = workdir / ".bin"
    dst.mkdir(parents=True, exist_ok=True)
    for f in src.iterdir():
        link = dst / f.name
        if link.is_symlink() or link.exists():
            continue
        if f.name == "px4" or f.name.endswith(".sh"):
            link.symlink_to(f)
        elif f.name.startswith("px4-"):
            link.symlink_to("px4")
    return dst / "px4"


def read_params(path: Path) -> dict[str, str]:
    """A NAME=value file (px4/*.params) -> {NAME: value}; `#` comments and blank lines skipped.
    ValueError names the file and line of anything else."""
    out = {}
    for n, raw in enumerate(Path(path).read_text().splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        name, sep, value = line.partition("=")
        name, value = name.strip(), value.strip()
        if not sep or not re.fullmatch(r"[A-Z][A-Z0-9_]*", name) or not value:
            raise ValueError(f"{path}:{n}: expected NAME=value, got {raw!r}")
        out[name] = value
    return out


@dataclass
class Px4SitlConfig:
    instance: int = 1  # PX4's -i: ports shift by it (0 is left to a developer's own PX4)
    lockstep: bool = True  # False: simplant steps on the wall clock (PX4 follows its time)
    scenario: str | None = "hover"
    vehicle: str = "quad_x"
    seed: int | None = None
    ideal: bool = False
    params_file: Path = PARAMS_FILE
    params: dict[str, str] = field(default_factory=dict)  # extra PX4_PARAM_*, win over the file
    log_dir: Path = field(default_factory=lambda: Path("runs/sitl"))
    python: str = sys.executable
    peers: Path | None = None  # None: find_peers()

    @property
    def sysid(self) -> int:
        return self.instance + 1

    @property
    def plant_port(self) -> int:
        return 4560 + self.instance

    @property
    def api_url(self) -> str:
        """Where a client listens for PX4's API link (it sends to 14540+I)."""
        return f"udpin:127.0.0.1:{14540 + self.instance}"

    @property
    def gcs_url(self) -> str:
        return "udpin:127.0.0.1:14550"

    def simplant_args(self) -> list[str]:
        a = ["-m", "simplant", "--px4", "--instance", str(self.instance)]
        a += ["--vehicle", self.vehicle, "--log", str(self.log_dir / "plant.csv")]
        if self.scenario:
            a += ["--scenario", self.scenario]
        if not self.lockstep:
            a.append("--realtime")
        if self.seed is not None:
            a += ["--seed", str(self.seed)]
        if self.ideal:
            a.append("--ideal")
        return a

    def px4_env(self) -> dict[str, str]:
        env = dict(os.environ, PX4_SIM_MODEL=PX4_MODEL)
        for k, v in {**read_params(self.params_file), **self.params}.items():
            env[f"PX4_PARAM_{k}"] = str(v)
        return env


class Px4Child(Child):
    """A non-Python child (PX4) with its own environment and folder; the rest is `Child`'s
    (supervised: own process group, dies with gs, bounded stop)."""

    def __init__(self, name: str, argv: list[str], log_path: Path, env: dict, cwd: Path) -> None:
        self.name = name
        self.log_path = log_path
        self._log = open(log_path, "w")  # noqa: SIM115 (closed in stop())
        self.p = supervise.spawn(argv, stdout=self._log, stderr=subprocess.STDOUT, env=env,
                                 cwd=cwd)  # fmt: skip


class Px4Sitl:
    """simplant + PX4; a context manager that stops both (PX4 first) whatever happened."""

    def __init__(self, cfg: Px4SitlConfig) -> None:
        self.cfg = cfg
        self.children: list[Child] = []
        self._lock = supervise.RunLock(cfg.log_dir)

    def ports(self) -> list[supervise.Port]:
        """What the children bind: simplant's TCP server, PX4's GCS and API links."""
        i = self.cfg.instance
        return [
            supervise.Port("tcp", self.cfg.plant_port, "simplant HIL (PX4's simulator link)"),
            supervise.Port("udp", 18570 + i, "PX4 GCS link"),
            supervise.Port("udp", 14580 + i, "PX4 API link"),
        ]

    def start(self) -> Px4Sitl:
        """Px4Missing if there is no PX4, SitlBusy if a port or the log folder is taken (both
        before anything starts); then simplant, and PX4 once the plant listens."""
        cfg = self.cfg
        peers = cfg.peers or find_peers()
        why = self._lock.acquire()
        if why is None:
            why = supervise.refuse_busy(self.ports())
            if why is not None:
                self._lock.release()
        if why is not None:
            raise SitlBusy(why)
        try:
            self.children.append(
                Child("simplant", cfg.simplant_args(), cfg.python, cfg.log_dir / "simplant.log")
            )
            self._wait_plant_listening(10.0)
            work = cfg.log_dir / "px4"
            work.mkdir(exist_ok=True)
            exe = px4_executable(peers, work)
            argv = [str(exe), "-d", "-i", str(cfg.instance), str(peers / "px4" / "etc")]
            log = cfg.log_dir / "px4.log"
            self.children.append(Px4Child("px4", argv, log, cfg.px4_env(), work))
        except BaseException:
            self.stop()
            raise
        return self

    def _wait_plant_listening(self, timeout_s: float) -> None:
        plant = self.children[0]
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if "simplant: link" in plant.tail(5):
                return
            if not plant.alive():
                raise RuntimeError(f"simplant exited with {plant.p.returncode}:\n{plant.tail()}")
            time.sleep(0.05)
        raise RuntimeError(f"simplant did not start within {timeout_s:g} s:\n{plant.tail()}")

    def dead(self) -> Child | None:
        return next((c for c in self.children if not c.alive()), None)

    def ready(self) -> bool:
        """PX4 said "Ready for takeoff!" (its commander, on simplant's sensors)."""
        px4 = next((c for c in self.children if c.name == "px4"), None)
        try:
            return px4 is not None and bool(READY_PATTERN.search(px4.log_path.read_text()))
        except OSError:
            return False

    def wait_ready(self, timeout_s: float) -> float:
        """Wall seconds until PX4 is ready; RuntimeError with the logs' tails otherwise."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            if self.ready():
                return time.monotonic() - t0
            d = self.dead()
            if d is not None:
                raise RuntimeError(f"{d.name} exited with {d.p.returncode}:\n{d.tail()}")
            time.sleep(0.1)
        tails = "\n".join(f"--- {c.name}:\n{c.tail()}" for c in self.children)
        raise RuntimeError(f"PX4 not ready for takeoff within {timeout_s:g} s\n{tails}")

    def stop(self) -> dict[str, int]:
        codes = {}
        for c in reversed(self.children):  # PX4 first, then the plant
            codes[c.name] = c.stop()
        self.children = []
        self._lock.release()
        return codes

    def __enter__(self) -> Px4Sitl:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def endpoints(self) -> dict[str, str]:
        c = self.cfg
        return {
            "autopilot": f"PX4 SITL ({PX4_MODEL}), instance {c.instance}, sysid {c.sysid}",
            "gcs (gs --link)": c.gcs_url,
            "api (MAVSDK, pymavlink)": c.api_url,
            "plant (HIL)": f"tcp 127.0.0.1:{c.plant_port}",
            "logs": str(c.log_dir),
        }


def run_px4_sitl(cfg: Px4SitlConfig, ready_timeout_s: float, duration_s: float | None,
                 console) -> dict[str, int]:  # fmt: skip
    """`gs sitl --autopilot px4`: start both, wait for PX4's "Ready for takeoff", print the
    endpoints, run until Ctrl-C / SIGTERM / SIGHUP / duration_s, stop both."""
    from rich.table import Table

    sitl = Px4Sitl(cfg)
    with supervise.parent_signals_as_interrupt():
        try:
            try:
                sitl.start()
                console.print(
                    f"starting simplant + PX4 SITL instance {cfg.instance} "
                    f"({'lockstep' if cfg.lockstep else 'real time'}), logs in {cfg.log_dir}"
                )
                waited = sitl.wait_ready(ready_timeout_s)
            except (Px4Missing, RuntimeError, ValueError, OSError) as e:
                raise GsError(str(e)) from None
            t = Table(title=f"PX4 on simplant ready ({waited:.1f} s)", show_header=False)
            for k, v in sitl.endpoints().items():
                t.add_row(k, v)
            console.print(t)
            console.print("Ctrl-C stops both processes.")
            end = math.inf if duration_s is None else time.monotonic() + duration_s
            while time.monotonic() < end:
                d = sitl.dead()
                if d is not None:
                    raise GsError(f"{d.name} exited with {d.p.returncode}:\n{d.tail()}")
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass
        finally:
            codes = sitl.stop()
    console.print(f"stopped: {codes}")
    return codes
