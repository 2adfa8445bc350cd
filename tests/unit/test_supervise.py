"""quadsil.supervise: children in their own group, dying with their parent, stopped in
bounded time; busy ports and held run folders refused."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from quadsil import supervise
from tests.support.procs import process_gone

SLEEPER = [sys.executable, "-c", "import time; time.sleep(60)"]


def _waitprocess_gone(pid: int, timeout_s: float = 10.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if process_gone(pid):
            return True
        time.sleep(0.02)
    return False


def test_child_has_its_own_process_group_and_stops() -> None:
    p = supervise.spawn(SLEEPER)
    try:
        assert os.getpgid(p.pid) == p.pid != os.getpgid(0)
    finally:
        code = supervise.stop(p, 5.0)
    assert code == -signal.SIGTERM


def test_stop_kills_a_child_that_ignores_the_signal_and_its_group() -> None:
    # the child ignores SIGTERM and leaves a grandchild in its group
    script = (
        "import signal, subprocess, sys, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
        "g = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)']); "
        "print(g.pid, flush=True); time.sleep(60)"
    )
    p = supervise.spawn([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert p.stdout is not None
    grandchild = int(p.stdout.readline())
    t0 = time.monotonic()
    code = supervise.stop(p, 0.5)
    assert code == -signal.SIGKILL
    assert time.monotonic() - t0 < 8.0  # bounded: 0.5 s grace, then SIGKILL
    assert _waitprocess_gone(grandchild)


def test_a_child_hears_sigint_even_when_we_ignore_it() -> None:
    # A test run started in the background (`make test &`: the shell ignores SIGINT for it)
    # passed the ignored disposition to every child, so gs never saw the Ctrl-C it was sent.
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        p = supervise.spawn(
            [sys.executable, "-c", "import time; print('up', flush=True); time.sleep(60)"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
    finally:
        signal.signal(signal.SIGINT, old)
    assert p.stdout is not None and p.stdout.readline().strip() == "up"
    t0 = time.monotonic()
    out = supervise.finish(p, 10.0, signal.SIGINT)
    assert p.returncode == -signal.SIGINT and "KeyboardInterrupt" in out, (p.returncode, out)
    assert time.monotonic() - t0 < 5.0


def test_child_dies_with_a_parent_killed_by_sigkill() -> None:
    parent_script = (
        "import sys, time; from quadsil import supervise; "
        f"p = supervise.spawn({SLEEPER!r}); print(p.pid, flush=True); time.sleep(60)"
    )
    parent = subprocess.Popen([sys.executable, "-c", parent_script], stdout=subprocess.PIPE,
                              text=True)  # fmt: skip
    try:
        assert parent.stdout is not None
        child = int(parent.stdout.readline())
        assert not process_gone(child)
        parent.kill()
        parent.wait(5)
        assert _waitprocess_gone(child), "the child outlived its SIGKILLed parent"
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait(5)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_parent_signals_become_keyboard_interrupt(sig: int) -> None:
    before = signal.getsignal(sig)
    with pytest.raises(KeyboardInterrupt), supervise.parent_signals_as_interrupt():
        os.kill(os.getpid(), sig)
        time.sleep(5)  # the handler raises at once; never reached
    assert signal.getsignal(sig) == before


def test_finish_returns_the_output() -> None:
    p = supervise.spawn([sys.executable, "-c", "print('hello'); import time; time.sleep(60)"],
                        stdout=subprocess.PIPE, text=True)  # fmt: skip
    assert p.stdout is not None
    assert p.stdout.readline() == "hello\n"
    assert supervise.finish(p, 5.0, signal.SIGTERM) == ""
    assert p.returncode == -signal.SIGTERM


def test_busy_ports_are_named_free_ones_pass() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as u, \
            socket.socket(socket.AF_INET, socket.SOCK_STREAM) as t:  # fmt: skip
        u.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as pymavlink's udpin
        u.bind(("127.0.0.1", 0))
        t.bind(("127.0.0.1", 0))
        t.listen()
        up, tp = u.getsockname()[1], t.getsockname()[1]
        why = supervise.refuse_busy([supervise.Port("udp", up, "plant"),
                                     supervise.Port("tcp", tp, "zenoh")])  # fmt: skip
        assert why is not None and f"udp {up} (plant)" in why and f"tcp {tp} (zenoh)" in why
    free = supervise.free_port()
    assert supervise.refuse_busy([supervise.Port("udp", free, "plant")]) is None


def test_run_lock_refuses_a_second_holder_until_released(tmp_path) -> None:
    a, b = supervise.RunLock(tmp_path / "run"), supervise.RunLock(tmp_path / "run")
    assert a.acquire() is None
    why = b.acquire()
    assert why is not None and f"pid {os.getpid()}" in why
    a.release()
    assert b.acquire() is None
    b.release()


def test_run_lock_dies_with_its_holder(tmp_path) -> None:
    script = (
        "import sys, time; from pathlib import Path; from quadsil import supervise; "
        f"lock = supervise.RunLock(Path({str(tmp_path)!r})); assert lock.acquire() is None; "
        "print('held', flush=True); time.sleep(60)"
    )
    holder = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline() == "held\n"
        assert supervise.RunLock(tmp_path).acquire() is not None
    finally:
        holder.kill()
        holder.wait(5)
    lock = supervise.RunLock(tmp_path)
    assert lock.acquire() is None  # no stale lock after a SIGKILL
    lock.release()
