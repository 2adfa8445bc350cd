"""Child processes that never outlive their parent: the one supervision helper.

Contract (used by `gs sitl`, `gs demo`, `gs bench`, experiments.sil and the tests):
- `spawn()` starts a child in a process group of its own (its pid is the group id), so a
  terminal's Ctrl-C reaches only the parent, which decides the shutdown order; on Linux the
  child gets SIGTERM the moment its parent dies, even of SIGKILL (`PR_SET_PDEATHSIG`, set
  between fork and exec; a parent already gone by then is caught by comparing getppid()).
- `stop()` ends one: a signal to its whole group (SIGTERM by default), a bounded wait, then
  SIGKILL to the group; never waits unbounded. `finish()` the same for a child whose output
  is a pipe, returning that output.
- `parent_signals_as_interrupt()` turns SIGTERM and SIGHUP of the parent into
  KeyboardInterrupt (as SIGINT already is), so the parent's `finally:` stops its children.
- `refuse_busy()` says which loopback ports a stack would bind are taken, before anything is
  started; `RunLock` holds a run folder for one running stack (flock: released by the kernel
  when the holder dies, so a killed stack never leaves a stale lock).

Caveat of PR_SET_PDEATHSIG: it fires when the *thread* that forked the child ends, so spawn
from a thread that lives as long as the child (the main thread in every user here).
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import os
import signal
import socket
import subprocess
import sys
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _die_with_parent(parent_pid: int, preexec: Callable[[], None] | None) -> Callable[[], None]:
    """The preexec_fn: SIGTERM when the parent dies; exit at once if it already has. libc is
    loaded here in the parent: the forked child only calls into it."""
    prctl = ctypes.CDLL(None, use_errno=True).prctl if sys.platform.startswith("linux") else None

    def run() -> None:
        if prctl is not None:
            prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
            if os.getppid() != parent_pid:  # died between fork and prctl: nobody would tell us
                os._exit(1)
        # The stop signals we send must reach the child. A parent started in the background
        # by a non-interactive shell (`cmd &`, nohup, some CI runners) ignores SIGINT, and an
        # ignored disposition is inherited across exec: Python then installs no
        # KeyboardInterrupt, and `stop(..., SIGINT)` / `finish()` would wait for nothing.
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, signal.SIG_DFL)
        if preexec is not None:
            preexec()

    return run


def spawn(
    args: Sequence[str],
    *,
    env: dict[str, str] | None = None,
    cwd: str | Path | None = None,
    stdin=subprocess.DEVNULL,
    stdout=None,
    stderr=None,
    text: bool = False,
    preexec: Callable[[], None] | None = None,
) -> subprocess.Popen:
    """`subprocess.Popen(args)` in a new process group that dies with this process.

    env: the whole environment (None: ours); preexec: runs in the child after the death
    signal is set and SIGINT/SIGTERM/SIGHUP are back to their defaults (CPU pinning,
    scheduling)."""
    return subprocess.Popen(
        list(args),
        env=env,
        cwd=cwd,
        stdin=stdin,
        stdout=stdout,
        stderr=stderr,
        text=text,
        start_new_session=True,
        preexec_fn=_die_with_parent(os.getpid(), preexec),
    )


def python_env(**extra: str) -> dict[str, str]:
    """Our environment for a Python child of this project: MAVLink 2 and unbuffered output."""
    return dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1", **extra)


def _signal_group(p: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(p.pid, sig)
    except ProcessLookupError:
        pass
    except PermissionError:  # not our group (a wrapper changed it): the child itself
        with contextlib.suppress(ProcessLookupError):
            p.send_signal(sig)


def stop(p: subprocess.Popen, timeout_s: float = 10.0, sig: int = signal.SIGTERM) -> int:
    """`sig` to the child's group, wait up to timeout_s, then SIGKILL to the group; its exit
    code (negative: the signal that ended it). A child already gone is only reaped; whatever
    it left in its group is killed too."""
    if p.poll() is None:
        _signal_group(p, sig)
        try:
            p.wait(timeout_s)
        except subprocess.TimeoutExpired:
            _signal_group(p, signal.SIGKILL)
            p.wait(5.0)
    # grandchildren of a child that ended (or was killed) must not survive it
    _signal_group(p, signal.SIGKILL)
    return p.returncode


def finish(p: subprocess.Popen, timeout_s: float = 10.0, sig: int = signal.SIGINT) -> str:
    """`stop()` for a child whose stdout is a text pipe: `sig` to its group unless it has
    ended, its remaining output read while it stops (so a full pipe cannot block it), SIGKILL
    after timeout_s; the output."""
    if p.poll() is None:
        _signal_group(p, sig)
    try:
        out, _ = p.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        _signal_group(p, signal.SIGKILL)
        out, _ = p.communicate(timeout=5.0)
    _signal_group(p, signal.SIGKILL)
    return out or ""


@contextlib.contextmanager
def parent_signals_as_interrupt(
    signals: Sequence[int] = (signal.SIGTERM, signal.SIGHUP),
) -> Iterator[None]:
    """Inside: SIGTERM and SIGHUP raise KeyboardInterrupt in the main thread, as Ctrl-C does,
    so `try/finally` blocks stop the children; the previous handlers are restored after.
    Outside the main thread it does nothing (Python allows handlers only there)."""

    def handler(signum: int, _frame: object) -> None:
        raise KeyboardInterrupt(signal.Signals(signum).name)

    old: dict[int, object] = {}
    try:
        for s in signals:
            old[s] = signal.signal(s, handler)
    except ValueError:  # not the main thread
        pass
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Port:
    """A loopback port a child will bind: 'udp' or 'tcp', its number, who binds it."""

    kind: str
    number: int
    owner: str


def port_taken(kind: str, number: int, host: str = "127.0.0.1") -> bool:
    """True if binding host:number fails with EADDRINUSE. UDP without SO_REUSEADDR, so a
    socket that set it (pymavlink's udpin does) still counts; TCP with it, so a connection
    of a stopped stack in TIME_WAIT does not (only a listener does)."""
    t = socket.SOCK_DGRAM if kind == "udp" else socket.SOCK_STREAM
    with socket.socket(socket.AF_INET, t) as s:
        if kind == "tcp":
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, number))
        except OSError as e:
            if e.errno == errno.EADDRINUSE:
                return True
            raise
    return False


def refuse_busy(ports: Sequence[Port]) -> str | None:
    """None if every port is free, else one sentence naming the taken ones and their owner."""
    taken = [p for p in ports if port_taken(p.kind, p.number)]
    if not taken:
        return None
    names = ", ".join(f"{p.kind} {p.number} ({p.owner})" for p in taken)
    return f"port(s) already in use: {names}; another stack running? (stop it or pick other ports)"


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A loopback port free right now (the kernel's choice), SOCK_DGRAM or SOCK_STREAM."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class RunLock:
    """An exclusive lock on `<folder>/.lock` for one running stack; `acquire()` returns None
    or why the folder is busy (with the holder's pid). Released by `release()` or the
    kernel when the holder dies. The file descriptor is not inherited by children."""

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self.path = self.folder / ".lock"
        self._fd: int | None = None

    def acquire(self) -> str | None:
        self.folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            return f"{self.folder} is in use by a running stack (pid {holder})"
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return None

    def release(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.ftruncate(self._fd, 0)
            os.close(self._fd)  # closing drops the flock
            self._fd = None

    def claim(self, ports: Sequence[Port]) -> str | None:
        """The folder, then the ports: None when both are ours (the lock held), else why not
        (and nothing held). What a launcher checks before it starts anything."""
        why = self.acquire()
        if why is None:
            why = refuse_busy(ports)
            if why is not None:
                self.release()
        return why
