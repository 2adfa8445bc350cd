"""`gs bench` as asked on the command line: defaults, scheduling, and which run it is."""


from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from groundstation.bench.phases import BenchConfig
from groundstation.bench.procs import recommended_sched
from groundstation.bench.report import run_bench, text_report
from groundstation.bench.soak import SoakConfig, SoakSample, run_soak, soak_text
from groundstation.link import UsageError

# --------------------------------------------------------------------------------------------
# `gs bench` (groundstation/cli/stack.py parses, this runs)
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
