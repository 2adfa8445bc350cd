"""Latency and jitter of the real processes (issue 7): simplant + autopilot in real time.

    .venv/bin/python -m bench.bench_realtime [--rate 500] [--duration 60] [--lockstep]
        [--plant-cpu 0] [--autopilot-cpu 1] [--priority 50] [--no-rt] [--no-zenoh]
        [--json results/bench/bench.json]

Flies two phases, each a fresh pair of processes for half the duration: a hover (scenario
`hover`, take-off to 1 m and hold, EKF) and a trajectory (the paper's scenario and reference,
EKF). Real time (default): both run `--realtime` at `--rate`; the wall window is the duration.
`--lockstep`: the plant runs `--duration` simulated seconds as fast as the pair can, and the
report adds the speed factor (simulated seconds per wall second).

Writes `--json` (figures: `period_error_us`, `sensor_to_actuator_us`, `round_trip_us`,
`controller_us`, `estimator_us`, each {n, mean, min, p50, p90, p99, p999, max} in us;
`deadline_misses`; `rate_hz`; `duration_s`; CPU use per process; load averages; targets met),
a histogram PNG and a text report next to it (same stem). docs/timing.md says what each figure
means and where it is measured. A benchmark measures; it asserts nothing (exit 0 unless a
process failed).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import resource
import select
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from autopilot.timing import N_BINS, TimingStat, bin_index, percentiles_from_counts

ROOT = Path(__file__).resolve().parents[1]
SIL = ROOT / "experiments" / "sil"
FIGURES = ("period_error_us", "sensor_to_actuator_us", "controller_us", "estimator_us")
PCTS = (50.0, 90.0, 99.0, 99.9)
CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100

# Each phase: (plant scenario, autopilot params TOML text; paths relative to experiments/sil).
PHASES: dict[str, tuple[str, str]] = {
    "hover": (
        "hover",
        '[estimator]\nname = "ekf"\n\n[flight]\nautostart_trajectory = "hover"\n',
    ),
    "trajectory": (
        "paper",
        f'[estimator]\nname = "ekf"\nparams = "{SIL / "estimator_paper.toml"}"\n\n'
        '[flight]\nautostart_trajectory = "paper"\n',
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
# processes
# --------------------------------------------------------------------------------------------
class Child:
    """A child process; its output lines are collected with their arrival time."""

    def __init__(self, args: list[str], preexec=None) -> None:
        env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
        self.p = subprocess.Popen(
            [sys.executable, "-m", *args],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            preexec_fn=preexec,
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
        raise RuntimeError(f"no {prefix!r} line within {timeout_s} s:\n{self.output}")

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
        if signal_first and self.p.poll() is None:
            self.p.send_signal(signal.SIGINT)
        try:
            self.p.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.p.kill()
            self.p.wait(5)
        t = time.monotonic()
        self._t.join(5)
        return _children_cpu_s() - before, t


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def proc_cpu_s(pid: int) -> float:
    """utime + stime of a running process (all its threads), from /proc/<pid>/stat."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # fields 14, 15 of stat(5)


def proc_ctx_switches(pid: int) -> tuple[int | None, int | None]:
    """(voluntary, involuntary) context switches of a process's main thread so far."""
    vol = invol = None
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("voluntary_ctxt_switches"):
                    vol = int(line.split()[1])
                elif line.startswith("nonvoluntary_ctxt_switches"):
                    invol = int(line.split()[1])
    except OSError:
        pass
    return vol, invol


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


def free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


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


def run_phase(name: str, cfg: BenchConfig, seconds: float, tmp: Path) -> PhaseResult:
    scenario, params_text = PHASES[name]
    params = tmp / f"{name}.toml"
    params.write_text(params_text)
    timing_json = tmp / f"{name}_timing.json"
    port = free_port(socket.SOCK_DGRAM)
    rate = f"{cfg.rate_hz:g}"
    plant_cmd = ["simplant", "--link", f"udpin:127.0.0.1:{port}", "--scenario", scenario,
                 "--seed", str(cfg.seed), "--rate", rate]  # fmt: skip
    ap_cmd = ["autopilot", "--plant", f"udpout:127.0.0.1:{port}", "--gcs", "none",
              "--api", "none", "--rate", rate, "--params", str(params),
              "--timing-json", str(timing_json)]  # fmt: skip
    if cfg.lockstep:
        plant_cmd += ["--duration", f"{seconds:g}"]
    else:
        plant_cmd.append("--realtime")
        ap_cmd.append("--realtime")
    if cfg.zenoh:
        ap_cmd += ["--zenoh-listen", f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"]
    else:
        ap_cmd.append("--no-zenoh")
    if cfg.autopilot_cpu is not None:
        ap_cmd += ["--cpu", str(cfg.autopilot_cpu)]
    if cfg.priority is not None:
        ap_cmd += ["--priority", str(cfg.priority)]
    plant = Child(plant_cmd, sched_preexec(cfg.plant_cpu, cfg.priority))
    ap: Child | None = None
    try:
        plant.wait_line("simplant: link", 30.0)
        ap = Child(ap_cmd)
        t_ap = ap.wait_line("autopilot: sysid", 60.0)
        time.sleep(0.5)  # both in their loops: the CPU window starts here
        t0 = time.monotonic()
        c0 = {"simplant": proc_cpu_s(plant.p.pid), "autopilot": proc_cpu_s(ap.p.pid)}
        sched = {"simplant": policy_of(plant.p.pid), "autopilot": policy_of(ap.p.pid)}
        if cfg.lockstep:
            plant_cpu, t_plant = plant.stop_and_reap(max(60.0, 20.0 * seconds), signal_first=False)
            ctx = {"simplant": (None, None), "autopilot": proc_ctx_switches(ap.p.pid)}
        else:
            time.sleep(max(0.0, t0 + seconds - time.monotonic()))
            ctx = {
                p: proc_ctx_switches(c.p.pid) for p, c in (("simplant", plant), ("autopilot", ap))
            }
            plant_cpu, t_plant = plant.stop_and_reap()
        ap_cpu, t_apx = ap.stop_and_reap()
    finally:
        for c in (plant, ap):
            if c is not None and c.p.poll() is None:
                c.p.kill()
                c.p.wait(5)
    stats = plant.line("simplant: stats ")
    if plant.p.returncode != 0 or stats is None:
        raise RuntimeError(f"simplant failed ({plant.p.returncode}):\n{plant.output}")
    if ap.p.returncode != 0 or not timing_json.exists():
        raise RuntimeError(f"autopilot failed ({ap.p.returncode}):\n{ap.output}")
    pstats = json.loads(stats)
    sim_s = pstats["steps"] / cfg.rate_hz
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
        sim_s=sim_s,
        stepping_wall_s=t_plant - t_ap,
        autopilot=json.loads(timing_json.read_text()),
        plant=pstats,
        cpu=cpu,
        sched=sched,
        load_after=os.getloadavg(),
    )


# --------------------------------------------------------------------------------------------
# merging and the report
# --------------------------------------------------------------------------------------------
def counts_from_histogram(hist: list) -> list[int]:
    """[[lower_us, upper_us, count], ...] (TimingStat.histogram) -> the full bin counts."""
    counts = [0] * N_BINS
    for lo, _hi, c in hist:
        counts[bin_index(lo)] += int(c)
    return counts


def merge_figure(parts: list[tuple[list, dict]]) -> dict:
    """One figure over several runs: percentiles from the summed histograms, exact n, mean,
    min and max from the runs' summaries."""
    counts = [0] * N_BINS
    n, total, lo, hi = 0, 0.0, math.inf, -math.inf
    for hist, summ in parts:
        for i, c in enumerate(counts_from_histogram(hist)):
            counts[i] += c
        k = int(summ.get("n") or 0)
        if k:
            n += k
            total += summ["mean"] * k
            lo, hi = min(lo, summ["min"]), max(hi, summ["max"])
    if n == 0:
        return {"n": 0}
    p50, p90, p99, p999 = percentiles_from_counts(counts, PCTS, lo, hi)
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


def _round(d: dict) -> dict:
    return {k: (round(v, 1) if isinstance(v, float) else v) for k, v in d.items()}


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
    for f in FIGURES:
        parts = [(p.autopilot["histograms"][f], p.autopilot[f]) for p in phases]
        rep[f] = _round(merge_figure(parts))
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


def text_report(rep: dict) -> str:
    lines = [
        f"quadsil timing benchmark: {rep['mode']}, {rep['rate_hz']:g} Hz, "
        f"{rep['duration_s']:.1f} s measured, zenoh {'on' if rep['zenoh'] else 'off'}",
        f"command: {rep['command']}",
        f"load average before {rep['load_average_before']}, after {rep['load_average_after']}"
        f" ({rep['cores']} cores)",
        "",
        f"{'figure (us)':<24}{'n':>8}{'p50':>9}{'p90':>9}{'p99':>9}{'p99.9':>9}{'max':>10}",
    ]
    for f in (*FIGURES[:2], "round_trip_us", *FIGURES[2:], "plant_step_lag_us"):
        s = rep.get(f)
        if not s or not s.get("n"):
            continue
        lines.append(
            f"{f:<24}{s['n']:>8}{s['p50']:>9.1f}{s['p90']:>9.1f}{s['p99']:>9.1f}"
            f"{s['p999']:>9.1f}{s['max']:>10.1f}"
        )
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
        lines.append(f"speed factor: {rep['speed_factor']}x real time ({rep['sim_s']} s simulated)")
    for k, ok in rep.get("targets", {}).items():
        lines.append(f"target {k}: {'met' if ok else 'MISSED'}")
    return "\n".join(lines) + "\n"


def plot_histograms(phases: list[PhaseResult], rep: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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


def run_bench(cfg: BenchConfig, json_path: Path, command: str) -> dict:
    load_before = os.getloadavg()
    seconds = cfg.duration_s / len(cfg.phases)
    with tempfile.TemporaryDirectory() as tmp:
        phases = [run_phase(name, cfg, seconds, Path(tmp)) for name in cfg.phases]
    rep = build_report(cfg, phases, load_before, command)
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(rep, indent=1, allow_nan=False) + "\n")
    text = text_report(rep)
    json_path.with_suffix(".txt").write_text(text)
    plot_histograms(phases, rep, json_path.with_suffix(".png"))
    return rep


# --------------------------------------------------------------------------------------------
# the wake-up strategy of a real-time loop (which one the plant should use)
# --------------------------------------------------------------------------------------------
WAKEUP_STRATEGIES = ("select", "spin", "timerfd")


def _timerfd():
    """A CLOCK_MONOTONIC timerfd via libc (os.timerfd_create arrived in Python 3.13)."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    fd = libc.timerfd_create(1, os.O_NONBLOCK)  # CLOCK_MONOTONIC
    if fd < 0:
        raise OSError(ctypes.get_errno(), "timerfd_create")

    class Timespec(ctypes.Structure):
        _fields_ = (("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long))

    class Itimerspec(ctypes.Structure):
        _fields_ = (("it_interval", Timespec), ("it_value", Timespec))

    def arm(deadline_s: float) -> None:
        sec = int(deadline_s)
        spec = Itimerspec(Timespec(0, 0), Timespec(sec, int((deadline_s - sec) * 1e9)))
        if libc.timerfd_settime(fd, 1, ctypes.byref(spec), None) != 0:  # TFD_TIMER_ABSTIME
            raise OSError(ctypes.get_errno(), "timerfd_settime")

    return fd, arm


def wakeup_lateness(
    strategy: str, rate_hz: float, seconds: float, spin_s: float = 200e-6
) -> dict[str, float]:
    """Wake at absolute deadlines t0 + k / rate for `seconds`, as the plant's real-time loop
    does; lateness (wake-up minus deadline, us) and the CPU the waiting cost (% of a core).

    select: one select() with the remaining time as timeout (what simplant does);
    spin: select() until `spin_s` before the deadline, then a busy loop on the clock;
    timerfd: an absolute CLOCK_MONOTONIC timerfd, select() on it."""
    from simplant.hil import _tighten_timer_slack

    _tighten_timer_slack()
    clock = time.monotonic  # CLOCK_MONOTONIC, as timerfd's
    dt = 1.0 / rate_hz
    stat = TimingStat()
    fd, arm = _timerfd() if strategy == "timerfd" else (None, None)
    cpu0 = time.thread_time()
    t0 = clock() + 0.01
    n = int(seconds * rate_hz)
    try:
        for k in range(1, n + 1):
            deadline = t0 + k * dt
            if strategy == "select":
                while (rem := deadline - clock()) > 0.0:
                    select.select([], [], [], rem)
            elif strategy == "spin":
                rem = deadline - spin_s - clock()
                if rem > 0.0:
                    select.select([], [], [], rem)
                while clock() < deadline:
                    pass
            elif strategy == "timerfd":
                arm(deadline)
                while clock() < deadline:
                    select.select([fd], [], [], dt)
                    with contextlib.suppress(BlockingIOError):
                        os.read(fd, 8)
            else:
                raise ValueError(f"unknown strategy {strategy!r} (known: {WAKEUP_STRATEGIES})")
            stat.add((clock() - deadline) * 1e6)
    finally:
        if fd is not None:
            os.close(fd)
    out = {k: round(v, 1) for k, v in stat.run_summary().items() if k != "n"}
    out["n"] = stat.count
    out["cpu_percent"] = round(100.0 * (time.thread_time() - cpu0) / (n * dt), 1)
    return out


def compare_wakeups(rate_hz: float, seconds: float, rounds: int, priority: int | None) -> dict:
    """Each strategy `rounds` times, interleaved so the machine's load hits them alike."""
    if priority is not None:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    res: dict[str, list[dict]] = {s: [] for s in WAKEUP_STRATEGIES}
    for _ in range(rounds):
        for s in WAKEUP_STRATEGIES:
            res[s].append(wakeup_lateness(s, rate_hz, seconds))
    return {
        "rate_hz": rate_hz,
        "seconds_each": seconds,
        "rounds": rounds,
        "policy": f"SCHED_FIFO {priority}" if priority is not None else "SCHED_OTHER",
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "results": res,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--rate", type=float, default=500.0, help="HIL and control rate, Hz")
    ap.add_argument("--duration", type=float, default=60.0, help="seconds, over all phases")
    ap.add_argument("--lockstep", action="store_true", help="lockstep: report the speed factor")
    ap.add_argument("--no-zenoh", action="store_true", help="autopilot without telemetry")
    ap.add_argument("--plant-cpu", type=int, help="pin simplant to this CPU")
    ap.add_argument("--autopilot-cpu", type=int, help="pin the autopilot loop to this CPU")
    ap.add_argument("--priority", type=int, help="SCHED_FIFO priority of both loops (1..99)")
    ap.add_argument(
        "--no-rt",
        action="store_true",
        help="no pinning, normal priority (default: the plant on the first allowed CPU, the "
        "autopilot on the second, both SCHED_FIFO 50 where permitted)",
    )
    ap.add_argument("--phases", default="hover,trajectory", help="comma-separated")
    ap.add_argument("--json", type=Path, default=ROOT / "results" / "bench" / "bench.json")
    ap.add_argument(
        "--wakeup",
        action="store_true",
        help="instead: compare the real-time wake-up strategies (select, spin, timerfd)",
    )
    ap.add_argument("--rounds", type=int, default=3, help="--wakeup: rounds per strategy")
    a = ap.parse_args(argv)
    if a.wakeup:
        each = a.duration / (a.rounds * len(WAKEUP_STRATEGIES))
        rep = compare_wakeups(a.rate, each, a.rounds, a.priority)
        print(json.dumps(rep, indent=1))
        return 0
    phases = tuple(x for x in a.phases.split(",") if x)
    unknown = [x for x in phases if x not in PHASES]
    if unknown or not phases:
        ap.error(f"--phases: unknown {unknown} (known: {', '.join(PHASES)})")
    auto = {} if a.no_rt else recommended_sched()
    cfg = BenchConfig(
        rate_hz=a.rate,
        duration_s=a.duration,
        lockstep=a.lockstep,
        zenoh=not a.no_zenoh,
        plant_cpu=a.plant_cpu if a.plant_cpu is not None else auto.get("plant_cpu"),
        autopilot_cpu=a.autopilot_cpu if a.autopilot_cpu is not None else auto.get("autopilot_cpu"),
        priority=a.priority if a.priority is not None else auto.get("priority"),
        phases=phases,
    )
    command = " ".join(
        ["python -m bench.bench_realtime", *(argv if argv is not None else sys.argv[1:])]
    )
    rep = run_bench(cfg, a.json, command)
    print(text_report(rep), end="")
    print(f"wrote {a.json}, {a.json.with_suffix('.txt')}, {a.json.with_suffix('.png')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
