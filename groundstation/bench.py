"""`gs bench`: the latency/jitter benchmark of the real processes (issue 7), and `--soak`.

    gs bench [--rate 500] [--duration 60] [--lockstep] [--plant-cpu N] [--autopilot-cpu N]
             [--priority P] [--no-rt] [--no-zenoh] [--json results/bench/bench.json]
    gs bench --soak [--duration 600] [--warmup 30] [--sample-every 10]

The benchmark flies two phases, each a fresh pair of processes for half the duration: a hover
(scenario `hover`, take-off to 1 m and hold, EKF) and a trajectory (the paper's scenario and
reference, EKF). Real time (default): both run `--realtime` at `--rate`; the wall window is
the duration. `--lockstep`: the plant runs `--duration` simulated seconds as fast as the pair
can, and the report adds the speed factor (simulated seconds per wall second).

The soak: ONE pair in real time for the whole duration, the ground station flying circle and
figure-8 back to back over MAVLink, sampling each process's RSS and the autopilot's rolling
timing (zenoh `timing` topic); the report says whether memory stayed flat and whether the
deadline behaviour drifted.

Like `gs sitl`, this never imports the autopilot or the plant: it starts them as processes
(`python -m simplant`, `python -m autopilot`) and reads what they document: the autopilot's
`--timing-json FILE` (figures + histograms [[lower_us, upper_us, count], ...]), the plant's
`simplant: stats {json}` line, zenoh telemetry. docs/timing.md says what each figure means.
A benchmark measures; it asserts nothing (exit 0 unless a process failed).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import resource
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from groundstation import benchfloor
from groundstation.link import GsError, UsageError
from quadsil import supervise
from quadsil.supervise import free_port

FIGURES = ("period_error_us", "sensor_to_actuator_us", "controller_us", "estimator_us")
PCTS = (50.0, 90.0, 99.0, 99.9)
CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100

# The paper phase's EKF parameters (= experiments/sil/estimator_paper.toml; a unit test keeps
# the two equal). Written into the run's temp dir, so an installed gs needs no repository.
PAPER_EKF_TOML = """\
# The paper's frame: local origin at the plant's home, not the first fix.
[origin]
mode = "configured"
lat_deg = 47.397742
lon_deg = 8.545594
alt_m = 488.0

# The paper's vehicle starts in the air, falling: initial attitude from ground truth once.
[ekf]
initial_attitude = "truth"
"""

# Each phase: (plant scenario, autopilot params TOML text; {ekf} = the EKF parameter file).
PHASES: dict[str, tuple[str, str]] = {
    "hover": (
        "hover",
        '[estimator]\nname = "ekf"\n\n[flight]\nautostart_trajectory = "hover"\n',
    ),
    "trajectory": (
        "paper",
        '[estimator]\nname = "ekf"\nparams = "{ekf}"\n\n[flight]\nautostart_trajectory = "paper"\n',
    ),
}

# Issue 7's targets: (figure, statistic, bound in us).
TARGETS_US = (
    ("period_error_us", "p99", 200.0),
    ("period_error_us", "max", 2000.0),
    ("sensor_to_actuator_us", "p50", 300.0),
    ("sensor_to_actuator_us", "p99", 1000.0),
)


# --------------------------------------------------------------------------------------------
# percentiles from the autopilot's histograms (its documented format, not its code)
# --------------------------------------------------------------------------------------------
def merge_histograms(hists: Iterable[Iterable[Sequence[float]]]) -> list[tuple[float, float, int]]:
    """Several [[lower_us, upper_us, count], ...] histograms on the same bins -> one, sorted."""
    acc: dict[tuple[float, float], int] = {}
    for hist in hists:
        for lo, hi, c in hist:
            acc[(float(lo), float(hi))] = acc.get((float(lo), float(hi)), 0) + int(c)
    return [(lo, hi, c) for (lo, hi), c in sorted(acc.items()) if c]


def histogram_percentiles(
    hist: Iterable[Sequence[float]],
    qs: Iterable[float],
    lo: float = -math.inf,
    hi: float = math.inf,
) -> list[float]:
    """Percentiles (0..100) of a [[lower_us, upper_us, count], ...] histogram: nearest rank
    (the bin of the ceil(q/100 n)-th smallest sample), as the bin's midpoint clamped to
    [lo, hi] (the exact min/max when known); NaN when empty. The autopilot's own rule
    (docs/timing.md), so merged phases give what one long run would have."""
    bins = sorted((float(a), float(b), int(c)) for a, b, c in hist if c)
    total = sum(c for _, _, c in bins)
    qs = list(qs)
    if total == 0:
        return [math.nan] * len(qs)
    out = []
    for q in qs:
        rank = min(total, max(1, math.ceil(total * q / 100.0 - 1e-9)))
        seen = 0
        for a, b, c in bins:
            seen += c
            if seen >= rank:
                out.append(min(max(0.5 * (a + b), lo), hi))
                break
    return out


def merge_figure(parts: list[tuple[list, dict]]) -> dict:
    """One figure over several runs (histogram, summary): percentiles from the summed
    histograms, exact n, mean, min and max from the runs' summaries."""
    n, total, lo, hi = 0, 0.0, math.inf, -math.inf
    for _hist, summ in parts:
        k = int(summ.get("n") or 0)
        if k:
            n += k
            total += summ["mean"] * k
            lo, hi = min(lo, summ["min"]), max(hi, summ["max"])
    if n == 0:
        return {"n": 0}
    merged = merge_histograms(h for h, _ in parts)
    p50, p90, p99, p999 = histogram_percentiles(merged, PCTS, lo, hi)
    return {"n": n, "mean": total / n, "min": lo, "p50": p50, "p90": p90, "p99": p99,
            "p999": p999, "max": hi}  # fmt: skip


def merge_plant(summaries: list[dict]) -> dict:
    """The plant prints percentiles only: the merged percentile lies between the runs', so the
    largest is reported (an upper bound); n, mean and max are exact."""
    s = [x for x in summaries if x.get("count")]
    if not s:
        return {"n": 0}
    n = sum(x["count"] for x in s)
    out = {"n": n, "mean": sum(x["mean"] * x["count"] for x in s) / n}
    for k in ("p50", "p90", "p99", "p999", "max"):
        out[k] = max(x[k] for x in s)
    if len(s) > 1:
        out["note"] = "percentiles: the largest of the phases' (an upper bound)"
    return out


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


# --------------------------------------------------------------------------------------------
# one phase
# --------------------------------------------------------------------------------------------
@dataclass
class BenchConfig:
    rate_hz: float = 500.0
    duration_s: float = 60.0  # total over the phases (wall in real time, simulated in lockstep)
    lockstep: bool = False
    zenoh: bool = True
    plant_cpu: int | None = None
    autopilot_cpu: int | None = None
    priority: int | None = None
    phases: tuple[str, ...] = ("hover", "trajectory")
    seed: int = 0
    spin_us: float = 0.0  # lockstep: both sides poll this long before sleeping (--spin-us)
    floor: bool = True  # real time: run the reference probe (and cyclictest) in the window
    # Called once in the middle of each real-time window with the pids {"simplant",
    # "autopilot", "probe_sender", "probe_receiver"} (tests inject stalls with it).
    window_hook: Callable[[dict[str, int]], None] | None = None


@dataclass
class PhaseResult:
    name: str
    wall_s: float  # measurement window
    sim_s: float  # the plant's simulated time at its stop
    stepping_wall_s: float  # from the autopilot's start line to the plant's stop
    autopilot: dict  # the autopilot's --timing-json
    plant: dict  # the plant's stats line
    cpu: dict[str, dict[str, float]] = field(default_factory=dict)
    sched: dict[str, dict] = field(default_factory=dict)
    load_after: tuple[float, float, float] = (0.0, 0.0, 0.0)
    probe: dict | None = None  # benchfloor receiver summary (with errors_us)
    cyclictest: dict | None = None
    steal: float | None = None  # share of all CPU time stolen by the hypervisor in the window


def plant_args(port: int, scenario: str, rate_hz: float, seed: int) -> list[str]:
    return ["simplant", "--link", f"udpin:127.0.0.1:{port}", "--scenario", scenario,
            "--seed", str(seed), "--rate", f"{rate_hz:g}"]  # fmt: skip


def autopilot_args(
    port: int, rate_hz: float, timing_json: Path, cpu: int | None, priority: int | None
) -> list[str]:
    """The autopilot on the plant port, no GCS/API links (callers add theirs), its timing
    report to `timing_json`, its loop pinned / FIFO as asked."""
    a = ["autopilot", "--plant", f"udpout:127.0.0.1:{port}", "--rate", f"{rate_hz:g}",
         "--timing-json", str(timing_json)]  # fmt: skip
    if cpu is not None:
        a += ["--cpu", str(cpu)]
    if priority is not None:
        a += ["--priority", str(priority)]
    return a


def phase_params(name: str, tmp: Path) -> Path:
    """The phase's autopilot parameter file (and the EKF file it names) in `tmp`."""
    ekf = tmp / "estimator_paper.toml"
    ekf.write_text(PAPER_EKF_TOML)
    params = tmp / f"{name}.toml"
    params.write_text(PHASES[name][1].replace("{ekf}", str(ekf)))
    return params


def _check_exit(plant: Child, ap: Child, timing_json: Path) -> dict:
    stats = plant.line("simplant: stats ")
    if plant.p.returncode != 0 or stats is None:
        raise GsError(f"simplant failed ({plant.p.returncode}):\n{plant.output}")
    if ap.p.returncode != 0 or not timing_json.exists():
        raise GsError(f"autopilot failed ({ap.p.returncode}):\n{ap.output}")
    return json.loads(stats)


def run_phase(name: str, cfg: BenchConfig, seconds: float, tmp: Path) -> PhaseResult:
    params = phase_params(name, tmp)
    timing_json = tmp / f"{name}_timing.json"
    port = free_port()
    plant_cmd = plant_args(port, PHASES[name][0], cfg.rate_hz, cfg.seed)
    ap_cmd = autopilot_args(port, cfg.rate_hz, timing_json, cfg.autopilot_cpu, cfg.priority)
    ap_cmd += ["--gcs", "none", "--api", "none", "--params", str(params)]
    if cfg.lockstep:  # unpaced: the benchmark measures how fast lockstep can go
        plant_cmd += ["--duration", f"{seconds:g}", "--speed-factor", "max"]
        if cfg.spin_us:
            plant_cmd += ["--spin-us", f"{cfg.spin_us:g}"]
            ap_cmd += ["--spin-us", f"{cfg.spin_us:g}"]
    else:
        plant_cmd.append("--realtime")
        ap_cmd.append("--realtime")
    if cfg.zenoh:
        ap_cmd += ["--zenoh-listen", f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"]
    else:
        ap_cmd.append("--no-zenoh")
    plant = Child(plant_cmd, sched_preexec(cfg.plant_cpu, cfg.priority))
    ap: Child | None = None
    floor: _Floor | None = None
    probe = cyclic = steal = None
    try:
        plant.wait_line("simplant: link", 30.0)
        ap = Child(ap_cmd)
        t_ap = ap.wait_line("autopilot: sysid", 60.0)
        time.sleep(0.5)  # both in their loops: the CPU window starts here
        if not cfg.lockstep:  # the autopilot's figures from here on (docs/timing.md)
            ap.p.send_signal(signal.SIGUSR1)
        t0 = time.monotonic()
        c0 = {"simplant": proc_cpu_s(plant.p.pid), "autopilot": proc_cpu_s(ap.p.pid)}
        sched = {"simplant": policy_of(plant.p.pid), "autopilot": policy_of(ap.p.pid)}
        if cfg.lockstep:
            plant_cpu, t_plant = plant.stop_and_reap(max(60.0, 20.0 * seconds), signal_first=False)
            ctx = {"simplant": (None, None), "autopilot": proc_ctx_switches(ap.p.pid)}
        else:
            floor = _Floor(cfg, seconds, tmp / f"{name}_probe.json") if cfg.floor else None
            if cfg.window_hook is not None:
                time.sleep(max(0.0, t0 + 0.5 * seconds - time.monotonic()))
                pids = {"simplant": plant.p.pid, "autopilot": ap.p.pid}
                if floor is not None:
                    pids.update(floor.pids())
                cfg.window_hook(pids)
            time.sleep(max(0.0, t0 + seconds - time.monotonic()))
            if floor is not None:
                probe, cyclic, steal = floor.finish()
            ctx = {
                p: proc_ctx_switches(c.p.pid) for p, c in (("simplant", plant), ("autopilot", ap))
            }
            plant_cpu, t_plant = plant.stop_and_reap()
        ap_cpu, t_apx = ap.stop_and_reap()
    finally:
        for c in (plant, ap):
            if c is not None:
                c.kill()
        if floor is not None:
            floor.kill()
    pstats = _check_exit(plant, ap, timing_json)
    cpu = {}
    for proc, total, t_end in (("simplant", plant_cpu, t_plant), ("autopilot", ap_cpu, t_apx)):
        used = total - c0[proc]
        wall = t_end - t0
        cpu[proc] = {
            "cpu_s": round(used, 3),
            "wall_s": round(wall, 3),
            "percent_of_one_core": round(100.0 * used / wall, 1) if wall > 0 else None,
            "voluntary_ctx_switches": ctx[proc][0],
            "involuntary_ctx_switches": ctx[proc][1],
        }
    return PhaseResult(
        name=name,
        wall_s=t_plant - t0,
        sim_s=pstats["steps"] / cfg.rate_hz,
        stepping_wall_s=t_plant - t_ap,
        autopilot=json.loads(timing_json.read_text()),
        plant=pstats,
        cpu=cpu,
        sched=sched,
        load_after=os.getloadavg(),
        probe=probe,
        cyclictest=cyclic,
        steal=steal,
    )


class _Floor:
    """The reference probe pair (and cyclictest, where installed) for one real-time window:
    the sender on the plant's CPU, the receiver and cyclictest on the autopilot's, all with
    the loops' policy and priority (groundstation.benchfloor)."""

    def __init__(self, cfg: BenchConfig, seconds: float, out: Path) -> None:
        self.out, self.rate_hz = out, cfg.rate_hz
        port = free_port()
        mod = "groundstation.benchfloor"
        rate, secs = f"{cfg.rate_hz:g}", f"{seconds:g}"
        self.cpu0 = benchfloor.read_cpu_times()
        self.recv = Child([mod, "recv", str(port), rate, secs, str(out)],
                          sched_preexec(cfg.autopilot_cpu, cfg.priority))
        time.sleep(0.1)  # bound before the first send (a lost first datagram costs nothing)
        self.send = Child([mod, "send", str(port), rate, secs],
                          sched_preexec(cfg.plant_cpu, cfg.priority))
        self.cyclic: subprocess.Popen | None = None
        if benchfloor.cyclictest_path():
            self.cyclic = subprocess.Popen(
                benchfloor.cyclictest_args(cfg.rate_hz, seconds, cfg.autopilot_cpu, cfg.priority),
                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                text=True)  # fmt: skip

    def pids(self) -> dict[str, int]:
        return {"probe_sender": self.send.p.pid, "probe_receiver": self.recv.p.pid}

    def finish(self) -> tuple[dict | None, dict | None, float | None]:
        """(probe summary, cyclictest summary, steal share) once the window is over."""
        steal = benchfloor.steal_fraction(self.cpu0, benchfloor.read_cpu_times())
        self.send.stop_and_reap(10.0, signal_first=False)
        self.recv.stop_and_reap(10.0, signal_first=False)
        probe = json.loads(self.out.read_text()) if self.out.exists() else None
        cyclic = None
        if self.cyclic is not None:
            try:
                text, _ = self.cyclic.communicate(timeout=10.0)
                cyclic = benchfloor.parse_cyclictest(text)
            except subprocess.TimeoutExpired:
                self.cyclic.kill()
                self.cyclic.communicate()
        return probe, cyclic, steal

    def kill(self) -> None:
        for c in (self.send, self.recv):
            c.kill()
        if self.cyclic is not None and self.cyclic.poll() is None:
            self.cyclic.kill()
            self.cyclic.wait(5)


# --------------------------------------------------------------------------------------------
# the report
# --------------------------------------------------------------------------------------------
def _round(d: dict) -> dict:
    return {k: (round(v, 1) if isinstance(v, float) else v) for k, v in d.items()}


def autopilot_figures(timings: list[dict]) -> dict[str, dict]:
    """Each autopilot figure over several --timing-json reports (summed histograms)."""
    return {f: _round(merge_figure([(t["histograms"][f], t[f]) for t in timings])) for f in FIGURES}


def build_report(cfg: BenchConfig, phases: list[PhaseResult], load_before, command: str) -> dict:
    rep: dict = {
        "mode": "lockstep" if cfg.lockstep else "realtime",
        "rate_hz": cfg.rate_hz,
        "duration_s": round(sum(p.wall_s for p in phases), 3),
        "command": command,
        "zenoh": cfg.zenoh,
        "load_average_before": [round(x, 2) for x in load_before],
        "load_average_after": [round(x, 2) for x in phases[-1].load_after],
        "cores": os.cpu_count(),
    }
    rep.update(autopilot_figures([p.autopilot for p in phases]))
    rep["round_trip_us"] = _round(merge_plant([p.plant["round_trip_us"] for p in phases]))
    if not cfg.lockstep:
        rep["plant_step_lag_us"] = _round(
            merge_plant([p.plant.get("step_lag_us", {}) for p in phases])
        )
    samples = sum(p.autopilot["counters"]["sensors"] for p in phases)
    misses = sum(p.autopilot["counters"]["deadline_misses"] for p in phases)
    rep["deadline_misses"] = misses
    rep["deadline_miss_fraction"] = misses / samples if samples else None
    rep["sensor_samples"] = samples
    rep["late_iterations"] = sum(p.autopilot["deadline_misses"] for p in phases)
    rep["worst_period_error_us"] = round(
        max(p.autopilot["worst_period_error_us"] for p in phases), 1
    )
    rep["plant_late_steps"] = sum(p.plant["late_steps"] for p in phases)
    rep["plant_zero_input_steps"] = sum(p.plant["zero_input_steps"] for p in phases)
    rep["plant_steps"] = sum(p.plant["steps"] for p in phases)
    cpu = {}
    for proc in ("simplant", "autopilot"):
        used = sum(p.cpu[proc]["cpu_s"] for p in phases)
        wall = sum(p.cpu[proc]["wall_s"] for p in phases)
        cpu[proc] = {
            "cpu_s": round(used, 2),
            "wall_s": round(wall, 2),
            "percent_of_one_core": round(100.0 * used / wall, 1) if wall else None,
        }
    rep["cpu"] = cpu
    rep["scheduling"] = phases[0].sched
    if cfg.lockstep:
        rep["spin_us"] = cfg.spin_us
        sim = sum(p.sim_s for p in phases)
        # The plant's own stepping time when it reports it (first step sent to the last taken),
        # else from the autopilot's start line to the plant's exit (a little longer).
        own = [p.plant.get("stepping_wall_s") or 0.0 for p in phases]
        wall = sum(own) if all(w > 0.0 for w in own) else sum(p.stepping_wall_s for p in phases)
        rep["sim_s"] = round(sim, 3)
        rep["speed_factor"] = round(sim / wall, 2) if wall > 0 else None
        rep["speed_factor_note"] = (
            "simulated s per wall s of the plant's stepping"
            if all(w > 0.0 for w in own)
            else "simulated s per wall s, autopilot start line to plant exit"
        )
    else:
        rep["targets"] = targets(rep)
        rep.update(floor_report(cfg.rate_hz, phases, rep))
    rep["phases"] = {
        p.name: {
            **{f: _round(p.autopilot[f]) for f in FIGURES},
            "round_trip_us": _round(p.plant["round_trip_us"]),
            "deadline_misses": p.autopilot["counters"]["deadline_misses"],
            "sensor_samples": p.autopilot["counters"]["sensors"],
            "plant_late_steps": p.plant["late_steps"],
            "wall_s": round(p.wall_s, 3),
            "sim_s": round(p.sim_s, 3),
            "cpu": p.cpu,
            "load_after": [round(x, 2) for x in p.load_after],
        }
        for p in phases
    }
    return rep


def floor_report(rate_hz: float, phases: list[PhaseResult], rep: dict) -> dict:
    """The machine's floor over the real-time windows (the probe pooled exactly, cyclictest's
    worst window, steal) and a verdict per period-error figure: ours or the machine's."""
    probes = [p.probe for p in phases if p.probe]
    if not probes:
        return {}
    dt = 1.0 / rate_hz
    errs = [e for pr in probes for e in pr.get("errors_us", [])]
    probe = benchfloor.summarize(errs, dt)
    ours = {**rep["period_error_us"], "misses": rep["late_iterations"]}
    ours_events = [ev for p in phases for ev in p.autopilot.get("late_events", [])]
    probe_events = [ev for pr in probes for ev in pr.get("late_events", [])]
    events = benchfloor.attribute(ours_events, probe_events)
    cyc = [p.cyclictest for p in phases if p.cyclictest]
    steal = [p.steal for p in phases if p.steal is not None]
    out: dict = {
        "floor": {
            "probe_period_error_us": probe,
            "cyclictest_latency_us": (max(cyc, key=lambda c: c["max"]) if cyc else None),
            "steal_fraction": round(max(steal), 5) if steal else None,
            "phases": {
                p.name: {k: v for k, v in (p.probe or {}).items() if k != "errors_us"}
                for p in phases
            },
        },
        "verdicts": benchfloor.verdicts(ours, probe, events, dt),
        "late_events": events,
    }
    return out


def floor_lines(rep: dict) -> list[str]:
    """The floor and the verdicts, for the text report."""
    fl = rep.get("floor")
    if not fl:
        return []
    pr = fl["probe_period_error_us"]
    lines = [
        "",
        "the machine's floor, same window (groundstation.benchfloor; docs/timing.md):",
        f"  probe period error p50 {pr['p50']:.1f}  p99 {pr['p99']:.1f}  max {pr['max']:.1f}"
        f" us, misses {pr['misses']} of {pr['n']}",
    ]
    cy = fl.get("cyclictest_latency_us")
    if cy:
        lines.append(f"  cyclictest wake-up latency p50 {cy['p50']:.0f}  p99 {cy['p99']:.0f}"
                     f"  max {cy['max']:.0f} us")  # fmt: skip
    else:
        lines.append("  cyclictest: not installed (apt-get install rt-tests)")
    st = fl.get("steal_fraction")
    lines.append(f"  steal: {100.0 * st:.2f} % of CPU time" if st is not None else "  steal: n/a")
    for k, v in rep.get("verdicts", {}).items():
        if k == "misses":
            also = f", the machine's {v['the_machines']}" if "the_machines" in v else ""
            lines.append(f"  verdict misses: ours {v['ours']}{also} (probe {v['probe']})"
                         f" -> {v['verdict']}")  # fmt: skip
        else:
            lines.append(
                f"  verdict period error {k}: ours {v['ours_us']:.1f} vs probe "
                f"{v['probe_us']:.1f} (+{v['margin_us']:g}) -> {v['verdict']}"
            )
    return lines


def targets(rep: dict) -> dict[str, bool]:
    # 500 Hz: all of them; faster rates: "the same p99 figures" and < 0.1 % misses.
    slow = rep["rate_hz"] <= 500.0
    out = {
        f"{f}.{k} <= {b:g}": bool(rep[f].get(k, math.inf) <= b)
        for f, k, b in TARGETS_US
        if slow or k == "p99"
    }
    frac = rep["deadline_miss_fraction"] or 0.0
    if slow:
        out["deadline_misses == 0"] = rep["deadline_misses"] == 0
    else:
        out["deadline_misses < 0.1 %"] = frac < 1e-3
    return out


def figure_table(rep: dict) -> list[str]:
    lines = [f"{'figure (us)':<24}{'n':>8}{'p50':>9}{'p90':>9}{'p99':>9}{'p99.9':>9}{'max':>10}"]
    for f in (*FIGURES[:2], "round_trip_us", *FIGURES[2:], "plant_step_lag_us"):
        s = rep.get(f)
        if not s or not s.get("n"):
            continue
        lines.append(
            f"{f:<24}{s['n']:>8}{s['p50']:>9.1f}{s['p90']:>9.1f}{s['p99']:>9.1f}"
            f"{s['p999']:>9.1f}{s['max']:>10.1f}"
        )
    return lines


def text_report(rep: dict) -> str:
    lines = [
        f"quadsil timing benchmark: {rep['mode']}, {rep['rate_hz']:g} Hz, "
        f"{rep['duration_s']:.1f} s measured, zenoh {'on' if rep['zenoh'] else 'off'}",
        f"command: {rep['command']}",
        f"load average before {rep['load_average_before']}, after {rep['load_average_after']}"
        f" ({rep['cores']} cores)",
        "",
        *figure_table(rep),
    ]
    frac = rep["deadline_miss_fraction"]
    lines += [
        "",
        f"deadline misses (sample > 1 period late): {rep['deadline_misses']} of "
        f"{rep['sensor_samples']} ({100.0 * (frac or 0.0):.3f} %); late iterations "
        f"{rep['late_iterations']}; plant late steps {rep['plant_late_steps']}",
        "CPU (% of one core): "
        + ", ".join(f"{k} {v['percent_of_one_core']}" for k, v in rep["cpu"].items()),
        "scheduling: " + json.dumps(rep["scheduling"]),
    ]
    if "speed_factor" in rep:
        lines.append(
            f"speed factor: {rep['speed_factor']}x real time ({rep['sim_s']} s simulated, "
            f"spin {rep.get('spin_us', 0):g} us)"
        )
    for k, ok in rep.get("targets", {}).items():
        lines.append(f"target {k}: {'met' if ok else 'MISSED'}")
    lines += floor_lines(rep)
    return "\n".join(lines) + "\n"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_histograms(phases: list[PhaseResult], rep: dict, path: Path) -> None:
    plt = _pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    for ax, f in zip(axes.flat, FIGURES, strict=True):
        for p in phases:
            hist = p.autopilot["histograms"][f]
            if not hist:
                continue
            edges = [h[0] for h in hist] + [hist[-1][1]]
            widths = [h[1] - h[0] for h in hist]
            density = [h[2] / w for h, w in zip(hist, widths, strict=True)]
            ax.stairs(density, edges, label=p.name, fill=False)
        s = rep[f]
        for k, style in (("p50", ":"), ("p99", "--"), ("max", "-")):
            if s.get(k) is not None and s.get("n"):
                ax.axvline(max(s[k], 0.5), color="k", ls=style, lw=0.8, label=f"{k} {s[k]:.0f} us")
        ax.set_xscale("symlog", linthresh=1.0)
        ax.set_xlim(left=0.0)
        ax.set_yscale("log")
        ax.set_title(f)
        ax.set_xlabel("us")
        ax.set_ylabel("samples per us")
        ax.legend(fontsize=7)
    rt = rep["round_trip_us"]
    fig.suptitle(
        f"{rep['mode']} {rep['rate_hz']:g} Hz, {rep['duration_s']:.0f} s; plant round trip "
        f"p50 {rt.get('p50', math.nan):.0f} / p99 {rt.get('p99', math.nan):.0f} us; "
        f"load {rep['load_average_before'][0]:.2f}"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_outputs(rep: dict, json_path: Path, text: str) -> None:
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(rep, indent=1, allow_nan=False) + "\n")
    json_path.with_suffix(".txt").write_text(text)


def run_bench(cfg: BenchConfig, json_path: Path, command: str) -> dict:
    """Both phases, then bench.json, bench.txt and bench.png (same stem as `json_path`)."""
    unknown = [x for x in cfg.phases if x not in PHASES]
    if unknown or not cfg.phases:
        raise UsageError(f"unknown phases {unknown} (known: {', '.join(PHASES)})")
    load_before = os.getloadavg()
    seconds = cfg.duration_s / len(cfg.phases)
    with tempfile.TemporaryDirectory() as tmp:
        phases = [run_phase(name, cfg, seconds, Path(tmp)) for name in cfg.phases]
    rep = build_report(cfg, phases, load_before, command)
    write_outputs(rep, json_path, text_report(rep))
    plot_histograms(phases, rep, json_path.with_suffix(".png"))
    return rep


# --------------------------------------------------------------------------------------------
# the soak: one pair for a long time, memory and deadline drift
# --------------------------------------------------------------------------------------------
MEMORY_BOUND_KB_PER_10MIN = 1024.0  # "memory flat": < 1 MB of growth per 10 min after warm-up
DRIFT_FACTOR = 2.0  # "no drift": the last minute's p99 within 2x the first minute's


@dataclass
class SoakConfig:
    rate_hz: float = 500.0
    duration_s: float = 600.0  # wall, from the autopilot's start line
    warmup_s: float = 30.0  # RSS "start" and the per-minute series begin here
    sample_s: float = 10.0  # RSS and timing sample period
    minute_s: float = 60.0  # length of a per-minute bin
    plant_cpu: int | None = None
    autopilot_cpu: int | None = None
    priority: int | None = None
    trajectories: tuple[str, ...] = ("circle", "figure8")
    takeoff_alt_m: float = 5.0
    seed: int = 0


def linear_slope(xs: Sequence[float], ys: Sequence[float]) -> float:
    """Least-squares slope dy/dx; 0 with fewer than two distinct x."""
    n = len(xs)
    if n < 2:
        return 0.0
    mx, my = sum(xs) / n, sum(ys) / n
    sxx = sum((x - mx) ** 2 for x in xs)
    if sxx == 0.0:
        return 0.0
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / sxx


_CDF_POINTS = (("p50", 0.5), ("p90", 0.9), ("p99", 0.99), ("p999", 0.999), ("max", 1.0))


def window_cdf(w: dict, x: float) -> float:
    """P(value <= x) of one rolling window {n, p50, p90, p99, p999, max} (the `timing`
    topic's figure), linear between its known quantiles (from 0 at 0 to 0.5 at p50)."""
    px, pf = 0.0, 0.0
    for k, f in _CDF_POINTS:
        v = float(w[k])
        if x < v:
            return pf + (f - pf) * (x - px) / (v - px) if v > px else pf
        px, pf = v, f
    return 1.0


def pooled_quantile(windows: Sequence[dict], q: float) -> float:
    """The q-th percentile (0..100) of the samples of several disjoint windows, each known by
    its quantiles only: x with sum(n_w F_w(x)) = q/100 sum(n_w), F_w as `window_cdf`. Exact
    when the windows are alike, and always between the smallest and largest window's own
    q-th percentile (a mixture's quantile lies between its components'). NaN if empty."""
    ws = [w for w in windows if w.get("n")]
    if not ws:
        return math.nan
    key = {50.0: "p50", 90.0: "p90", 99.0: "p99", 99.9: "p999"}.get(q)
    if key is None:
        raise ValueError(f"q must be one of 50, 90, 99, 99.9, got {q}")
    lo, hi = min(float(w[key]) for w in ws), max(float(w[key]) for w in ws)
    total = sum(w["n"] for w in ws)
    target = q / 100.0
    for _ in range(60):  # bisection on a monotone function: 60 halvings reach float precision
        mid = 0.5 * (lo + hi)
        if sum(w["n"] * window_cdf(w, mid) for w in ws) / total < target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@dataclass
class SoakSample:
    t_s: float  # since the autopilot's start line
    rss_kb: dict[str, int | None]
    period_error_p99_us: float | None  # the latest rolling window's (1 s)
    late_iterations: int | None
    load1: float


@dataclass
class TimingWindow:
    t_s: float
    iterations: int
    late_iterations: int
    period_error_us: dict  # {n, p50, p90, p99, p999, max} of the window


def disjoint_windows(payloads: Sequence[tuple[float, dict]]) -> list[TimingWindow]:
    """From the `timing` topic's samples (10 Hz, each over the last `window` iterations) the
    ones that do not overlap: the next is taken once `window` more iterations have run."""
    out: list[TimingWindow] = []
    last = -math.inf
    for t, p in payloads:
        it, win = int(p["iterations"]), int(p.get("window") or 1)
        if it - last >= win and p.get("period_error_us", {}).get("n"):
            out.append(TimingWindow(t, it, int(p["late_iterations"]), p["period_error_us"]))
            last = it
    return out


def minute_bins(
    windows: Sequence[TimingWindow], t_start: float, t_end: float, minute_s: float
) -> list[dict]:
    """[t_start, t_end] in equal bins of about `minute_s`: per bin the pooled period-error
    p99, the largest window max and the deadline misses (late iterations) in it."""
    n_bins = max(1, round((t_end - t_start) / minute_s))
    width = (t_end - t_start) / n_bins
    before = [w for w in windows if w.t_s < t_start]
    late0 = before[-1].late_iterations if before else 0
    out = []
    for i in range(n_bins):
        a, b = t_start + i * width, t_start + (i + 1) * width
        ws = [w for w in windows if a <= w.t_s < b or (i == n_bins - 1 and w.t_s == b)]
        late1 = ws[-1].late_iterations if ws else late0
        out.append(
            {
                "t_start_s": round(a, 1),
                "t_end_s": round(b, 1),
                "windows": len(ws),
                "period_error_p99_us": _r1(pooled_quantile([w.period_error_us for w in ws], 99.0)),
                "period_error_max_us": _r1(
                    max((w.period_error_us["max"] for w in ws), default=None)
                ),
                "deadline_misses": late1 - late0,
            }
        )
        late0 = late1
    return out


def _r1(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else round(v, 1)


def rss_summary(samples: Sequence[SoakSample], proc: str, warmup_s: float) -> dict:
    """RSS after warm-up and at the end (kB), growth, least-squares slope (kB/min)."""
    pts = [(s.t_s, s.rss_kb[proc]) for s in samples if s.t_s >= warmup_s and s.rss_kb.get(proc)]
    if not pts:
        return {"samples": 0}
    ts, kb = [t for t, _ in pts], [float(v) for _, v in pts]
    return {
        "samples": len(pts),
        "start_t_s": round(ts[0], 1),
        "start_kb": int(kb[0]),
        "end_t_s": round(ts[-1], 1),
        "end_kb": int(kb[-1]),
        "growth_kb": int(kb[-1] - kb[0]),
        "slope_kb_per_min": round(60.0 * linear_slope(ts, kb), 1),
    }


def soak_verdict(rss: dict[str, dict], minutes: list[dict]) -> dict:
    """Memory flat: every process grew < 1 MB per 10 min after warm-up (end - start, scaled
    to the span, and the fitted slope). No deadline drift: the last bin's p99 within 2x the
    first's, the fitted p99 trend rising less than the first bin's p99 over the run, and the
    last bin's misses within 2x the first's (at least 1)."""
    mem = {}
    for proc, r in rss.items():
        if not r.get("samples"):
            mem[proc] = False
            continue
        span_min = max((r["end_t_s"] - r["start_t_s"]) / 60.0, 1e-9)
        allowed = MEMORY_BOUND_KB_PER_10MIN * max(1.0, span_min / 10.0)
        mem[proc] = (
            r["growth_kb"] < allowed and r["slope_kb_per_min"] < MEMORY_BOUND_KB_PER_10MIN / 10.0
        )
    valid = [m for m in minutes if m["period_error_p99_us"] is not None]
    p99 = [m["period_error_p99_us"] for m in valid]
    drift_ok = False
    rise = None
    if p99:
        mids = [0.5 * (m["t_start_s"] + m["t_end_s"]) for m in valid]
        rise = linear_slope(mids, p99) * (mids[-1] - mids[0]) if len(mids) > 1 else 0.0
        misses_ok = minutes[-1]["deadline_misses"] <= DRIFT_FACTOR * max(
            1, minutes[0]["deadline_misses"]
        )
        drift_ok = p99[-1] <= DRIFT_FACTOR * p99[0] and rise < p99[0] and misses_ok
    return {
        "memory_flat": all(mem.values()) and bool(mem),
        "memory_flat_per_process": mem,
        "memory_bound": f"< {MEMORY_BOUND_KB_PER_10MIN:g} kB per 10 min after warm-up",
        "no_deadline_drift": drift_ok,
        "p99_first_us": p99[0] if p99 else None,
        "p99_last_us": p99[-1] if p99 else None,
        "p99_trend_rise_us": _r1(rise),
        "drift_bound": "last bin p99 <= 2x first; fitted rise < first bin p99; "
        "last bin misses <= 2x max(1, first)",
    }


def soak_report(
    cfg: SoakConfig,
    samples: Sequence[SoakSample],
    payloads: Sequence[tuple[float, dict]],
    t_end: float,
    extra: dict,
) -> dict:
    """soak.json from what was recorded (pure: the unit tests feed it synthetic data)."""
    windows = disjoint_windows(payloads)
    rss = {p: rss_summary(samples, p, cfg.warmup_s) for p in ("simplant", "autopilot")}
    minutes = minute_bins(windows, min(cfg.warmup_s, t_end), t_end, cfg.minute_s)
    return {
        "mode": "soak",
        "rate_hz": cfg.rate_hz,
        "duration_s": round(t_end, 1),
        "warmup_s": cfg.warmup_s,
        "sample_s": cfg.sample_s,
        **extra,
        "rss": rss,
        "minutes": minutes,
        "timing_windows": len(windows),
        "verdict": soak_verdict(rss, minutes),
        "samples": [
            {
                "t_s": round(s.t_s, 2),
                "rss_kb": s.rss_kb,
                "period_error_p99_us": _r1(s.period_error_p99_us),
                "late_iterations": s.late_iterations,
                "load1": round(s.load1, 2),
            }
            for s in samples
        ],
        # Each 1 s window: [t_s, period error p99, max (us), late iterations so far].
        "windows": [
            [round(w.t_s, 2), w.period_error_us["p99"], w.period_error_us["max"], w.late_iterations]
            for w in windows
        ],
    }


def soak_text(rep: dict) -> str:
    v = rep["verdict"]
    lines = [
        f"quadsil soak: real time {rep['rate_hz']:g} Hz, {rep['duration_s']:.0f} s, warm-up "
        f"{rep['warmup_s']:g} s, trajectories flown {rep.get('trajectories_flown')}",
        f"command: {rep.get('command')}",
        f"load average before {rep.get('load_average_before')}, after "
        f"{rep.get('load_average_after')}",
        "",
    ]
    for proc, r in rep["rss"].items():
        if r.get("samples"):
            lines.append(
                f"RSS {proc}: {r['start_kb']} kB at {r['start_t_s']:g} s -> {r['end_kb']} kB at "
                f"{r['end_t_s']:g} s ({r['growth_kb']:+d} kB, {r['slope_kb_per_min']:+.1f} kB/min)"
            )
    lines.append("")
    lines.append(f"{'bin (s)':<16}{'windows':>8}{'p99 (us)':>10}{'max (us)':>10}{'misses':>8}")
    for m in rep["minutes"]:
        lines.append(
            f"{m['t_start_s']:>6.0f}-{m['t_end_s']:<8.0f}{m['windows']:>8}"
            f"{m['period_error_p99_us'] or math.nan:>10.1f}"
            f"{m['period_error_max_us'] or math.nan:>10.1f}{m['deadline_misses']:>8}"
        )
    if rep.get("run"):
        lines += ["", "whole run (autopilot histograms):", *figure_table(rep["run"])]
        lines.append(f"deadline misses: {rep['run'].get('deadline_misses')}")
    lines += [
        "",
        f"memory flat ({v['memory_bound']}): {'yes' if v['memory_flat'] else 'NO'}",
        f"no deadline drift ({v['drift_bound']}): {'yes' if v['no_deadline_drift'] else 'NO'}",
    ]
    return "\n".join(lines) + "\n"


def plot_soak(rep: dict, path: Path) -> None:
    plt = _pyplot()
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    for proc in ("simplant", "autopilot"):
        pts = [(s["t_s"], s["rss_kb"].get(proc)) for s in rep["samples"]]
        pts = [(t, v / 1024.0) for t, v in pts if v]
        if pts:
            ax1.plot([t for t, _ in pts], [v for _, v in pts], marker=".", label=proc)
    ax1.axvline(rep["warmup_s"], color="k", ls=":", lw=0.8, label="end of warm-up")
    ax1.set_ylabel("RSS (MB)")
    ax1.legend(fontsize=8)
    win = rep["windows"]
    if win:
        ax2.plot([w[0] for w in win], [w[1] for w in win], lw=0.5, alpha=0.5, label="1 s windows")
    for m in rep["minutes"]:
        if m["period_error_p99_us"] is not None:
            ax2.hlines(m["period_error_p99_us"], m["t_start_s"], m["t_end_s"], colors="C3", lw=2)
    ax2.plot([], [], color="C3", lw=2, label="per-minute p99 (pooled)")
    ax2.set_yscale("log")
    ax2.set_ylabel("period error p99 (us)")
    ax2.set_xlabel("s since the autopilot started")
    ax2.legend(fontsize=8)
    v = rep["verdict"]
    fig.suptitle(
        f"soak {rep['rate_hz']:g} Hz, {rep['duration_s']:.0f} s: memory flat "
        f"{'yes' if v['memory_flat'] else 'NO'}, "
        f"no drift {'yes' if v['no_deadline_drift'] else 'NO'}"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


class TimingListener:
    """The autopilot's zenoh `timing` topic only (not the 100 Hz state): (t, payload) list."""

    def __init__(self, endpoint: str, sysid: int, t0: float) -> None:
        import zenoh

        from groundstation.record import zenoh_config
        from quadsil import wire

        self.t0 = t0
        self.payloads: list[tuple[float, dict]] = []
        self.session = zenoh.open(zenoh_config(None, [endpoint]))
        self.sub = self.session.declare_subscriber(wire.zenoh_key(sysid, "timing"), self._on)

    def _on(self, sample) -> None:
        with contextlib.suppress(ValueError, UnicodeDecodeError):
            self.payloads.append(
                (time.monotonic() - self.t0, json.loads(sample.payload.to_bytes()))
            )

    def latest(self) -> dict | None:
        return self.payloads[-1][1] if self.payloads else None

    def close(self) -> None:
        try:
            self.sub.undeclare()
        finally:
            self.session.close()


class SoakStopped(Exception):
    """The soak's time is up: ends the flying thread's MAVLink wait."""


def _fly(
    link,
    names: Sequence[str],
    alt_m: float,
    stop: threading.Event,
    flown: list,
    errors: list,
    events: list,
):
    """Arm, take off, then the trajectories in turn until `stop` (a thread: MAVLink waits)."""
    from groundstation import commands

    def check_stop() -> None:  # run by every MAVLink wait (VehicleLink's periodic jobs)
        if stop.is_set():
            raise SoakStopped

    link.add_periodic(0.05, check_stop)
    try:
        events.append((time.monotonic(), "arm"))
        commands.arm(link, wait_s=60.0)
        events.append((time.monotonic(), "takeoff"))
        commands.takeoff(link, alt_m)
        commands.wait_takeoff_done(link, 60.0)
        i = 0
        while not stop.is_set():
            name = names[i % len(names)]
            events.append((time.monotonic(), f"start {name}"))
            commands.start_trajectory(link, commands.TrajectoryRequest(name))
            commands.wait_trajectory(link, 120.0)
            flown.append(name)
            i += 1
    except SoakStopped:
        pass
    except Exception as e:  # reported in soak.json
        errors.append(f"{type(e).__name__}: {e}")


def run_soak(cfg: SoakConfig, json_path: Path, command: str, progress=None) -> dict:
    """One pair in real time for `duration_s`, flying; soak.json/.txt/.png next to json_path."""
    from groundstation.link import VehicleLink

    load_before = os.getloadavg()
    port, gcs_port = free_port(), free_port()
    zenoh_ep = f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"
    samples: list[SoakSample] = []
    flown: list[str] = []
    events: list[tuple[float, str]] = []  # (monotonic s, what): when the gs commanded what
    errors: list[str] = []
    stop = threading.Event()
    with tempfile.TemporaryDirectory() as tmp:
        timing_json = Path(tmp) / "timing.json"
        ap_cmd = autopilot_args(port, cfg.rate_hz, timing_json, cfg.autopilot_cpu, cfg.priority)
        ap_cmd += ["--realtime", "--gcs", f"udpout:127.0.0.1:{gcs_port}",
                   "--gcs-bind", f"127.0.0.1:{free_port()}", "--api", "none",
                   "--zenoh-listen", zenoh_ep]  # fmt: skip
        plant = Child(
            [*plant_args(port, "hover", cfg.rate_hz, cfg.seed), "--realtime"],
            sched_preexec(cfg.plant_cpu, cfg.priority),
        )
        ap: Child | None = None
        link = listener = flyer = None
        try:
            plant.wait_line("simplant: link", 30.0)
            link = VehicleLink(f"udpin:127.0.0.1:{gcs_port}", 1, 10.0, fallback=False, quiet=True)
            ap = Child(ap_cmd)
            t0 = ap.wait_line("autopilot: sysid", 60.0)
            sched = {"simplant": policy_of(plant.p.pid), "autopilot": policy_of(ap.p.pid)}
            listener = TimingListener(zenoh_ep, 1, t0)
            flyer = threading.Thread(
                target=_fly,
                args=(link, cfg.trajectories, cfg.takeoff_alt_m, stop, flown, errors, events),
                daemon=True,
            )
            flyer.start()
            pids = {"simplant": plant.p.pid, "autopilot": ap.p.pid}
            k = 0
            while True:
                t_next = t0 + min(k * cfg.sample_s, cfg.duration_s)
                time.sleep(max(0.0, t_next - time.monotonic()))
                for name, c in (("simplant", plant), ("autopilot", ap)):
                    if c.p.poll() is not None:
                        raise GsError(f"{name} exited with {c.p.returncode}:\n{c.output}")
                last = listener.latest() or {}
                samples.append(
                    SoakSample(
                        t_s=time.monotonic() - t0,
                        rss_kb={n: proc_status(pid, "VmRSS")["VmRSS"] for n, pid in pids.items()},
                        period_error_p99_us=last.get("period_error_us", {}).get("p99"),
                        late_iterations=last.get("late_iterations"),
                        load1=os.getloadavg()[0],
                    )
                )
                if progress is not None:
                    progress(samples[-1], flown, errors)
                if t_next >= t0 + cfg.duration_s:
                    break
                k += 1
            t_end = time.monotonic() - t0
            stop.set()
            flyer.join(2.0)
            payloads = list(listener.payloads)
            listener.close()
            listener = None
            ap.stop_and_reap()
            plant.stop_and_reap()
        finally:
            stop.set()
            if flyer is not None:
                flyer.join(2.0)  # its next MAVLink wait raises SoakStopped
            if listener is not None:
                listener.close()
            for c in (ap, plant):
                if c is not None:
                    c.kill()
            if link is not None:
                link.close()
        pstats = _check_exit(plant, ap, timing_json)
        timing = json.loads(timing_json.read_text())
    run = autopilot_figures([timing])
    run["round_trip_us"] = _round(merge_plant([pstats["round_trip_us"]]))
    run["deadline_misses"] = timing["counters"]["deadline_misses"]
    run["sensor_samples"] = timing["counters"]["sensors"]
    extra = {
        "command": command,
        "load_average_before": [round(x, 2) for x in load_before],
        "load_average_after": [round(x, 2) for x in os.getloadavg()],
        "cores": os.cpu_count(),
        "scheduling": sched,
        "trajectories_flown": len(flown),
        "trajectories": flown,
        "flight_events": [[round(t - t0, 2), what] for t, what in events],
        "flight_errors": errors,
        "run": run,
    }
    rep = soak_report(cfg, samples, payloads, t_end, extra)
    write_outputs(rep, json_path, soak_text(rep))
    plot_soak(rep, json_path.with_suffix(".png"))
    return rep


# --------------------------------------------------------------------------------------------
# `gs bench` (groundstation/cli.py parses, this runs)
# --------------------------------------------------------------------------------------------
# Lockstep polling window (simplant/autopilot --spin-us) when each loop has its own CPU: a
# loopback ping-pong costs ~14 us polled against ~90 us woken by select (docs/timing.md).
LOCKSTEP_SPIN_US = 300.0


@dataclass
class BenchRequest:
    """The `gs bench` options, as given (None: the default)."""

    rate_hz: float = 500.0
    duration_s: float | None = None  # default 60 s (bench), 600 s (soak)
    lockstep: bool = False
    plant_cpu: int | None = None
    autopilot_cpu: int | None = None
    priority: int | None = None
    no_rt: bool = False
    zenoh: bool = True
    json_path: Path | None = None  # default results/bench/bench.json or soak.json
    phases: tuple[str, ...] = ("hover", "trajectory")
    soak: bool = False
    warmup_s: float = 30.0
    sample_s: float = 10.0
    spin_us: float | None = None  # lockstep: None = LOCKSTEP_SPIN_US when pinned, else 0

    def spin(self, sched: dict[str, int | None]) -> float:
        """Lockstep polling window: explicit wins; by default only with each loop pinned to a
        CPU of its own (polling then saves the wake-ups; without, it steals the peer's CPU)."""
        if self.spin_us is not None:
            return self.spin_us
        pc, ac = sched.get("plant_cpu"), sched.get("autopilot_cpu")
        return LOCKSTEP_SPIN_US if pc is not None and ac is not None and pc != ac else 0.0

    def sched(self) -> dict[str, int | None]:
        """Explicit options win; otherwise docs/timing.md's recommendation (unless --no-rt)."""
        auto = {} if self.no_rt else recommended_sched()
        given = {"plant_cpu": self.plant_cpu, "autopilot_cpu": self.autopilot_cpu,
                 "priority": self.priority}  # fmt: skip
        return {k: v if v is not None else auto.get(k) for k, v in given.items()}


def run_request(req: BenchRequest, command: str, say=print) -> tuple[dict, Path]:
    """Run what `gs bench` asked; print the text report; (report, JSON path)."""
    if req.soak and req.lockstep:
        raise UsageError("--soak runs in real time: drop --lockstep")
    results = Path("results") / "bench"
    if req.soak:
        path = req.json_path or results / "soak.json"
        cfg = SoakConfig(
            rate_hz=req.rate_hz,
            duration_s=req.duration_s or 600.0,
            warmup_s=req.warmup_s,
            sample_s=req.sample_s,
            **req.sched(),
        )

        def progress(s: SoakSample, flown: list, errors: list) -> None:
            rss = ", ".join(f"{k} {v / 1024.0:.1f} MB" for k, v in s.rss_kb.items() if v)
            p99 = "?" if s.period_error_p99_us is None else f"{s.period_error_p99_us:.0f} us"
            err = f"; {errors[-1]}" if errors else ""
            say(
                f"soak {s.t_s:6.1f} s: RSS {rss}; period error p99 {p99}; late "
                f"{s.late_iterations}; trajectories {len(flown)}{err}"
            )

        rep = run_soak(cfg, path, command, progress)
        text = soak_text(rep)
    else:
        path = req.json_path or results / "bench.json"
        sched = req.sched()
        cfg = BenchConfig(
            rate_hz=req.rate_hz,
            duration_s=req.duration_s or 60.0,
            lockstep=req.lockstep,
            zenoh=req.zenoh,
            phases=req.phases,
            spin_us=req.spin(sched) if req.lockstep else 0.0,
            **sched,
        )
        rep = run_bench(cfg, path, command)
        text = text_report(rep)
    say(text.rstrip("\n"))
    say(f"wrote {path}, {path.with_suffix('.txt')}, {path.with_suffix('.png')}")
    return rep, path
