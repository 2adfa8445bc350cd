"""Start the real programs as child processes, and talk to them like a ground station.

Every process started here is stopped by the caller's context manager, with a bounded wait;
every wait has a timeout.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil

from quadsil import supervise

ROOT = Path(__file__).resolve().parents[2]


class Proc:
    """A child process whose output is collected in the background (never blocks on a pipe)."""

    def __init__(
        self,
        args: list[str],
        name: str,
        *,
        module: bool = True,
        cwd: Path | None = None,
        env: dict[str, str] | None = None,
        stdin: bool = False,
        prefix: list[str] | None = None,
    ) -> None:
        """`python -m args...` (module=True) or `python args...` (a script path first), in
        cwd (default the repository), with env added to ours, stdin a pipe if asked; simplant
        in lockstep gets `--speed-factor max` unless args pace it themselves; prefix
        runs it through a wrapper that execs it (`ip netns exec NS`), so signals still reach
        the program."""
        self.name = name
        if module and args[:1] == ["simplant"] and not {"--speed-factor", "--realtime"} & set(args):
            # the suite runs lockstep unpaced (PX4_SIM_SPEED_FACTOR's "as fast as possible");
            # a test that wants real-time pacing says --speed-factor itself
            args = [*args, "--speed-factor", "max"]
        # supervised (quadsil.supervise): its own process group, dies with the test run
        self.p = supervise.spawn(
            [*(prefix or []), sys.executable, *(["-m"] if module else []), *args],
            cwd=cwd or ROOT,
            env=supervise.python_env(**(env or {})),
            stdin=subprocess.PIPE if stdin else None,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self) -> None:
        assert self.p.stdout is not None
        for line in self.p.stdout:
            self.lines.append(line.rstrip("\n"))

    @property
    def output(self) -> str:
        return "\n".join(self.lines)

    def alive(self) -> bool:
        return self.p.poll() is None

    def stop(self, timeout: float = 30.0) -> int:
        """SIGINT (a terminal's Ctrl-C) to its group, bounded wait, then SIGKILL. 30 s: a
        `gs sitl` of three vehicles stops six children in turn, which a busy machine (load
        7 on 2 cores) took over 10 s to do; a test that checks the exit code sees -9 then."""
        supervise.stop(self.p, timeout, signal.SIGINT)
        self._t.join(2)
        return self.p.returncode


@contextlib.contextmanager
def running(*procs: Proc) -> Iterator[tuple[Proc, ...]]:
    try:
        yield procs
    finally:
        for p in reversed(procs):
            p.stop()


def process_gone(pid: int) -> bool:
    """No such process, or a zombie (dead, waiting for whoever reaps it)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rpartition(")")[2].split()[0] == "Z"
    except FileNotFoundError:
        return True


def wait_for(pred: Callable[[], object], timeout: float, what: str, poll: float = 0.02) -> object:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(poll)
    raise TimeoutError(f"timed out after {timeout:g} s waiting for {what}")


class Gcs:
    """A minimal ground station on udpin:127.0.0.1:PORT (where the autopilot sends)."""

    def __init__(self, port: int, sysid: int = 255) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=sysid, source_component=190, dialect="common"
        )
        self.conn.mav.robust_parsing = True
        self.target = 1

    def recv(self, types: list[str] | str | None, timeout: float):
        return self.conn.recv_match(type=types, blocking=True, timeout=timeout)

    def wait_heartbeat(self, timeout: float = 20.0):
        m = self.recv("HEARTBEAT", timeout)
        if m is None:
            raise TimeoutError("no HEARTBEAT from the autopilot")
        self.target = m.get_srcSystem()
        self.conn.mav.heartbeat_send(6, 8, 0, 0, 4)  # a GCS, so the autopilot sees us
        return m

    def drain(self) -> int:
        """Read (and drop) everything queued on our socket; how many messages. A test that
        stopped reading for seconds has a full receive buffer (212 kB) in which the kernel
        drops whatever comes next, an ACK included: a real ground station reads all along."""
        n = 0
        while self.conn.recv_match(blocking=False) is not None:
            n += 1
        return n

    def command(self, cmd: int, *params: float, timeout: float = 5.0):
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(self.target, 1, cmd, 0, *p)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = self.recv("COMMAND_ACK", end - time.monotonic())
            if m is not None and m.command == cmd:
                return m
        raise TimeoutError(f"no COMMAND_ACK for command {cmd}")

    def close(self) -> None:
        self.conn.close()
