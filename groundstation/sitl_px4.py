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

import os
import re
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from groundstation.link import GsError
from groundstation.sitl import Child, ChildStack, SitlBusy, serve
from quadsil import supervise, wire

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
    # lockstep held to F x real time (simplant --speed-factor, PX4_SIM_SPEED_FACTOR for PX4);
    # "max": as fast as both answer (tests)
    speed_factor: str = "1"
    plant_args: list[str] = field(default_factory=list)  # more simplant options (--duration)

    @property
    def sysid(self) -> int:
        return self.instance + 1

    @property
    def plant_port(self) -> int:
        return wire.PLANT_PORT + self.instance

    @property
    def api_url(self) -> str:
        """Where a client listens for PX4's API link (it sends to 14540+I)."""
        return f"udpin:127.0.0.1:{wire.API_PORT + self.instance}"

    @property
    def gcs_url(self) -> str:
        return f"udpin:127.0.0.1:{wire.GCS_PORT}"

    def simplant_args(self) -> list[str]:
        a = ["-m", "simplant", "--px4", "--instance", str(self.instance)]
        a += ["--vehicle", self.vehicle, "--log", str(self.log_dir / "plant.csv")]
        if self.scenario:
            a += ["--scenario", self.scenario]
        if not self.lockstep:
            a.append("--realtime")
        else:
            a += ["--speed-factor", self.speed_factor]
        if self.seed is not None:
            a += ["--seed", str(self.seed)]
        if self.ideal:
            a.append("--ideal")
        return a + list(self.plant_args)

    def px4_env(self) -> dict[str, str]:
        env = dict(os.environ, PX4_SIM_MODEL=PX4_MODEL)
        env.pop("PX4_SIM_SPEED_FACTOR", None)  # PX4 follows the plant's clock in lockstep
        if self.lockstep and self.speed_factor not in ("max", "inf"):
            env["PX4_SIM_SPEED_FACTOR"] = self.speed_factor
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


class Px4Sitl(ChildStack):
    """simplant + PX4; a context manager that stops both (PX4 first) whatever happened."""

    def __init__(self, cfg: Px4SitlConfig) -> None:
        super().__init__(cfg.log_dir)
        self.cfg = cfg

    def ports(self) -> list[supervise.Port]:
        """What the children bind: simplant's TCP server, PX4's GCS and API links."""
        i = self.cfg.instance
        return [
            supervise.Port("tcp", self.cfg.plant_port, "simplant HIL (PX4's simulator link)"),
            supervise.Port("udp", wire.GCS_BIND_PORT + i, "PX4 GCS link"),
            supervise.Port("udp", wire.API_BIND_PORT + i, "PX4 API link"),
        ]

    def start(self) -> Px4Sitl:
        """Px4Missing if there is no PX4, SitlBusy if a port or the log folder is taken (both
        before anything starts); then simplant, and PX4 once the plant listens."""
        cfg = self.cfg
        peers = cfg.peers or find_peers()
        why = self._lock.claim(self.ports())
        if why is not None:
            raise SitlBusy(why)
        try:
            self.children.append(
                Child("simplant", cfg.simplant_args(), cfg.python, cfg.log_dir / "simplant.log")
            )
            self._wait_plant_listening(10.0)
            work = (cfg.log_dir / "px4").resolve()  # PX4 runs in it: argv must not be relative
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
    sitl = Px4Sitl(cfg)
    with supervise.parent_signals_as_interrupt():  # SIGTERM, SIGHUP as Ctrl-C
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
            serve(sitl, console, f"PX4 on simplant ready ({waited:.1f} s)", duration_s)
        except KeyboardInterrupt:
            pass
        finally:
            codes = sitl.stop()
    console.print(f"stopped: {codes}")
    return codes


def sitl_command(instance: int, realtime: bool, scenario: str | None, seed: int | None,
                 log_dir: Path, duration_s: float | None, ready_timeout_s: float, console,
                 speed_factor: str = "1") -> dict[str, int]:  # fmt: skip
    """`gs sitl --autopilot px4 --instance I`: the CLI's whole hook is a call to this."""
    if not 0 <= instance <= 9:
        raise GsError(f"--instance {instance}: PX4 SITL takes 0..9")
    cfg = Px4SitlConfig(instance=instance, lockstep=not realtime, scenario=scenario, seed=seed,
                        log_dir=log_dir, speed_factor=speed_factor)  # fmt: skip
    return run_px4_sitl(cfg, ready_timeout_s, duration_s, console)


def main(argv: list[str] | None = None) -> int:
    """`python -m groundstation.sitl_px4`: the launcher on its own (what `gs sitl --autopilot
    px4` runs)."""
    import argparse

    from rich.console import Console

    p = argparse.ArgumentParser(prog="python -m groundstation.sitl_px4", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--instance", type=int, default=1, help="PX4 instance I (ports + I)")
    p.add_argument("--log-dir", type=Path, default=Path("runs/sitl"), help="run folder")
    p.add_argument("--scenario", default="hover", help="simplant scenario")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--realtime", action="store_true", help="simplant on the wall clock")
    p.add_argument("--duration", type=float, default=None, help="stop after S wall seconds")
    p.add_argument("--timeout", type=float, default=60.0, help="wait S for PX4 to be ready")
    p.add_argument("--speed-factor", default="1", help="lockstep at F x real time, or max")
    a = p.parse_args(argv)
    console = Console()
    try:
        sitl_command(a.instance, a.realtime, a.scenario, a.seed, a.log_dir, a.duration,
                     a.timeout, console, a.speed_factor)  # fmt: skip
    except GsError as e:
        Console(stderr=True).print(f"[red]error:[/] {e}")
        return e.code
    return 0


if __name__ == "__main__":
    sys.exit(main())
