"""Real MAVLink peers for tests: PX4 SITL and ArduCopter SITL from ``../shared/peers``.

Found at ``$QUADSIL_PEERS`` or ``<repo>/../shared/peers``; tests that need one call
:func:`require_px4` / :func:`require_arducopter`, which skip with a reason elsewhere.

Instance numbers are global across the suite (each peer's ports shift by its instance, and
PX4's GCS link always sends to 14550): every test module takes its own from
:data:`INSTANCES`, so no two tests can share a port even when run in parallel.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path

import pytest

from quadsil import supervise

REPO = Path(__file__).resolve().parents[1]

# One instance per test module that starts a peer (PX4 allows 0..9; instance 0 is left to
# a developer's own PX4 on its default ports). Add a row when a module needs one.
INSTANCES: dict[str, int] = {
    "px4_simplant": 1,
    "px4_simplant_offboard": 2,
    "px4_gs_simplant": 3,  # px4-plant (was px4_compare: make compare not done)
    "px4_differential": 4,
    "px4_sih_gs": 5,
    "px4_ftp": 6,
    "px4_sitl_launcher": 7,  # px4-plant (was px4_bench: gs bench --autopilot px4 not done)
    "px4_sih_mavsdk": 8,
    "px4_gs_sitl_cli": 9,  # `gs sitl --autopilot px4` through the CLI
    "arducopter_differential": 1,
    "arducopter_gs": 2,
}


def peers_dir() -> Path | None:
    """The peers folder, or None when this machine has none."""
    env = os.environ.get("QUADSIL_PEERS")
    candidates = [Path(env)] if env else []
    candidates.append(REPO.parent / "shared" / "peers")
    for c in candidates:
        if (c / "run-px4").exists():
            return c
    return None


def require_px4() -> Path:
    d = peers_dir()
    if d is None or not (d / "px4" / "bin" / "px4").exists():
        pytest.skip("PX4 SITL not found ($QUADSIL_PEERS or ../shared/peers)")
    return d


def require_arducopter() -> Path:
    d = peers_dir()
    if d is None or not (d / "ardupilot" / "bin" / "arducopter").exists():
        pytest.skip("ArduCopter SITL not found ($QUADSIL_PEERS or ../shared/peers)")
    return d


@contextmanager
def px4(model: str, instance: int, workdir: Path, *, params: Mapping[str, float] | None = None,
        speed_factor: float | None = None, log_name: str = "px4.log") -> Iterator[subprocess.Popen]:
    """Run ``run-px4 MODEL INSTANCE WORKDIR`` in its own process group; stop it on exit.

    ``params`` become ``PX4_PARAM_<NAME>`` variables; its console goes to ``workdir/log_name``.
    """
    d = require_px4()
    env = dict(os.environ)
    for k, v in (params or {}).items():
        env[f"PX4_PARAM_{k}"] = str(v)
    if speed_factor is not None:
        env["PX4_SIM_SPEED_FACTOR"] = str(speed_factor)
    workdir.mkdir(parents=True, exist_ok=True)
    log = open(workdir / log_name, "wb")  # noqa: SIM115 - closed below
    cmd = [str(d / "run-px4"), model, str(instance), str(workdir / "px4")]
    if not os.access(d / "px4" / "bin" / "px4-param", os.X_OK):
        cmd = _px4_direct(d, model, instance, workdir, env)
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            env=env, start_new_session=True)
    try:
        yield proc
    finally:
        supervise.stop(proc)  # TERM to the group, bounded wait, KILL (quadsil.supervise)
        log.close()


def _px4_direct(d: Path, model: str, instance: int, workdir: Path, env: dict) -> list[str]:
    """run-px4's command for a peers folder whose `px4-*` command links arrived as plain
    3-byte files (a copy that flattened symlinks): rcS then fails on every `px4-param`
    ("Permission denied") and boots no airframe. PX4 finds its commands next to its binary,
    so give it a private bin/ with the binary and real links."""
    bindir = workdir / ".bin"
    bindir.mkdir(parents=True, exist_ok=True)
    for f in (d / "px4" / "bin").iterdir():
        dst = bindir / f.name
        if dst.exists() or dst.is_symlink():
            continue
        if f.name.startswith("px4-") and not f.name.endswith(".sh"):
            dst.symlink_to("px4")
        else:
            shutil.copy(f, dst)
            dst.chmod(0o755)
    rundir = workdir / "px4"
    rundir.mkdir(parents=True, exist_ok=True)
    env["PX4_SIM_MODEL"] = model
    return ["/bin/sh", "-c", 'cd "$1" && exec "$2" -d -i "$3" "$4"', "px4",
            str(rundir), str(bindir / "px4"), str(instance), str(d / "px4" / "etc")]


@contextmanager
def arducopter(instance: int, workdir: Path, *, speedup: float = 10.0,
               log_name: str = "arducopter.log") -> Iterator[subprocess.Popen]:
    """Run ``run-arducopter INSTANCE WORKDIR --speedup N``; MAVLink on TCP 5760+10*instance."""
    d = require_arducopter()
    workdir.mkdir(parents=True, exist_ok=True)
    log = open(workdir / log_name, "wb")  # noqa: SIM115 - closed below
    proc = subprocess.Popen([str(d / "run-arducopter"), str(instance), str(workdir / "ardu"),
                             "--speedup", str(speedup)],
                            stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        yield proc
    finally:
        supervise.stop(proc)  # TERM to the group, bounded wait, KILL (quadsil.supervise)
        log.close()


def wait_for(pred, timeout_s: float, interval_s: float = 0.05, what: str = "condition"):
    """Poll ``pred()`` until it returns a truthy value or ``timeout_s`` of wall time passes."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(interval_s)
    raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")
