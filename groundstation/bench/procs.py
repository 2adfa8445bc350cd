"""The benchmark's child processes: start (supervised), read their lines, CPU and context
switches from /proc, pinning and SCHED_FIFO (as `taskset` + `chrt`)."""


from __future__ import annotations

import contextlib
import os
import resource
import signal
import subprocess
import sys
import threading
import time

from groundstation.bench.histograms import CLK_TCK
from groundstation.link import GsError
from quadsil import supervise


# --------------------------------------------------------------------------------------------
# processes
# --------------------------------------------------------------------------------------------
class Child:
    """`python -m <args>`; its output lines are collected with their arrival time."""

    def __init__(self, args: list[str], preexec=None) -> None:
        self.p = supervise.spawn(
            [sys.executable, "-m", *args],
            env=supervise.python_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            preexec=preexec,
        )
        self.lines: list[tuple[float, str]] = []
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self) -> None:
        assert self.p.stdout is not None
        for line in self.p.stdout:
            self.lines.append((time.monotonic(), line.rstrip("\n")))

    def wait_line(self, prefix: str, timeout_s: float) -> float:
        """Arrival time of the first line starting with `prefix` (bounded wait)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for t, line in list(self.lines):
                if line.startswith(prefix):
                    return t
            if self.p.poll() is not None and not self._t.is_alive():
                break
            time.sleep(0.01)
        raise GsError(f"no {prefix!r} line within {timeout_s} s:\n{self.output}")

    def line(self, prefix: str) -> str | None:
        for _, line in self.lines:
            if line.startswith(prefix):
                return line[len(prefix) :]
        return None

    @property
    def output(self) -> str:
        return "\n".join(line for _, line in self.lines)

    def stop_and_reap(
        self, timeout_s: float = 15.0, signal_first: bool = True
    ) -> tuple[float, float]:
        """SIGINT (unless it is to end by itself), bounded wait (then SIGKILL); (CPU seconds of
        its whole life, from the reaped child's rusage; the reap time)."""
        before = _children_cpu_s()
        if not signal_first:
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.p.wait(timeout_s)
        supervise.stop(self.p, timeout_s, signal.SIGINT)
        t = time.monotonic()
        self._t.join(5)
        return _children_cpu_s() - before, t

    def kill(self) -> None:
        supervise.stop(self.p, 0.0, signal.SIGKILL)


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def proc_cpu_s(pid: int) -> float:
    """utime + stime of a running process (all its threads), from /proc/<pid>/stat."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # fields 14, 15 of stat(5)


def proc_status(pid: int, *keys: str) -> dict[str, int | None]:
    """Integer fields of /proc/<pid>/status (VmRSS in kB, context switches...); None if gone."""
    out: dict[str, int | None] = dict.fromkeys(keys)
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                name, _, rest = line.partition(":")
                if name in out:
                    out[name] = int(rest.split()[0])
    except OSError:
        pass
    return out


def proc_ctx_switches(pid: int) -> tuple[int | None, int | None]:
    """(voluntary, involuntary) context switches of a process's main thread so far."""
    s = proc_status(pid, "voluntary_ctxt_switches", "nonvoluntary_ctxt_switches")
    return s["voluntary_ctxt_switches"], s["nonvoluntary_ctxt_switches"]


def sched_preexec(cpu: int | None, priority: int | None):
    """A preexec_fn pinning the child to `cpu` and raising it to SCHED_FIFO `priority` (as
    `taskset -c CPU chrt -f PRIORITY ...`); None when neither is asked."""
    if cpu is None and priority is None:
        return None

    def apply() -> None:
        if cpu is not None:
            os.sched_setaffinity(0, {cpu})
        if priority is not None:
            # Not permitted: the parent reports the child's actual policy (policy_of).
            with contextlib.suppress(PermissionError):
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))

    return apply


def policy_of(pid: int) -> dict[str, object]:
    try:
        pol = os.sched_getscheduler(pid)
        prio = os.sched_getparam(pid).sched_priority
        cpus = sorted(os.sched_getaffinity(pid))
    except OSError as e:
        return {"error": str(e)}
    name = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO"}.get(pol, str(pol))
    return {"policy": name, "priority": prio, "cpus": cpus}


def rt_permitted() -> bool:
    """SCHED_FIFO allowed to us: root (CAP_SYS_NICE) or an RLIMIT_RTPRIO above 0."""
    if os.geteuid() == 0:
        return True
    try:
        return resource.getrlimit(resource.RLIMIT_RTPRIO)[0] > 0
    except (AttributeError, ValueError, OSError):
        return False


def recommended_sched(priority: int = 50) -> dict[str, int | None]:
    """docs/timing.md's recommendation: one CPU per loop (on >= 2 CPUs), SCHED_FIFO where
    permitted (the priority clamped to the rtprio limit for non-root users)."""
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    out: dict[str, int | None] = {"plant_cpu": None, "autopilot_cpu": None, "priority": None}
    if len(cpus) >= 2:
        out["plant_cpu"], out["autopilot_cpu"] = cpus[0], cpus[1]
    if rt_permitted():
        limit = resource.getrlimit(resource.RLIMIT_RTPRIO)[0] if os.geteuid() else 99
        if limit == resource.RLIM_INFINITY:
            limit = 99
        out["priority"] = max(2, min(priority, int(limit)))
    return out
