"""One measured phase: a fresh plant + autopilot pair (and the machine's floor probe) for a
window; what each phase flies."""


from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from groundstation.bench import floor as benchfloor
from groundstation.bench.procs import Child, policy_of, proc_cpu_s, proc_ctx_switches, sched_preexec
from groundstation.link import GsError
from quadsil.supervise import free_port

# The paper phase's EKF parameters (= experiments/sil/estimator_paper.toml; a unit test keeps
# the two equal). Written into the run's temp dir, so an installed gs needs no repository.
PAPER_EKF_TOML = """\
# The paper's frame: local origin at the plant's home, not the first fix.
[origin]
mode = "configured"
lat_deg = 47.397742
lon_deg = 8.545594
alt_m = 488.0

# The paper's vehicle starts in the air, falling: initial attitude from ground truth once,
# and xi_0 (zero velocity) from the first HIL_STATE_QUATERNION, as the paper assumes both known.
[ekf]
initial_attitude = "truth"
initial_position = "truth"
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


def check_exit(plant: Child, ap: Child, timing_json: Path) -> dict:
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
            ctx = {
                p: proc_ctx_switches(c.p.pid) for p, c in (("simplant", plant), ("autopilot", ap))
            }
            plant_cpu, t_plant = plant.stop_and_reap()  # the window ends here, for both
            if floor is not None:  # its sender ends `seconds` after its own start
                probe, cyclic, steal = floor.finish()
        ap_cpu, t_apx = ap.stop_and_reap()
    finally:
        for c in (plant, ap):
            if c is not None:
                c.kill()
        if floor is not None:
            floor.kill()
    pstats = check_exit(plant, ap, timing_json)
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
    the loops' policy and priority (groundstation.bench.floor)."""

    def __init__(self, cfg: BenchConfig, seconds: float, out: Path) -> None:
        self.out, self.rate_hz = out, cfg.rate_hz
        port = free_port()
        mod = "groundstation.bench.floor"
        rate, secs = f"{cfg.rate_hz:g}", f"{seconds:g}"
        # Pinned from the start, SCHED_FIFO only once imported (floor.raise_to_fifo): a
        # start-up at the loops' priority on their CPUs would stall them.
        fifo = ["--fifo", str(cfg.priority)] if cfg.priority is not None else []
        self.cpu0 = benchfloor.read_cpu_times()
        self.recv = Child([mod, "recv", str(port), rate, secs, str(out), *fifo],
                          sched_preexec(cfg.autopilot_cpu, None))  # fmt: skip
        time.sleep(0.1)  # bound before the first send (a lost first datagram costs nothing)
        self.send = Child([mod, "send", str(port), rate, secs, *fifo],
                          sched_preexec(cfg.plant_cpu, None))  # fmt: skip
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
