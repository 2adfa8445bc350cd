"""How many vehicles one machine flies in lockstep at real-time speed or better (issue 9).

    .venv/bin/python -m bench.bench_scale [--max 6] [--duration 10] [--rate 500] [--no-zenoh]
        [--json results/bench/scale.json]

For N = 1, 2, 3, ... (up to --max): N simplant + autopilot pairs, each in lockstep at --rate,
each hovering (scenario `hover`, the autopilot's autostart takes off to 1 m and holds, EKF)
for --duration simulated seconds. All the autopilots start first (they speak first and wait
for their plant), then all the plants, so the pairs step together. Per N: each pair's speed
factor (simulated seconds / the plant's own `stepping_wall_s`), the slowest and the mean,
how long all N stepped at once (overlap), the CPU used by the 2N processes over the run
(cores, and us of CPU per exchange = per plant step, both sides together), the load average.
Stops after the first N whose slowest pair falls below 1x. Writes --json and prints a table;
docs/scale.md has the figures and what bounds them. A benchmark measures; it asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from groundstation.bench import (
    Child,
    autopilot_args,
    free_port,
    phase_params,
    plant_args,
    proc_cpu_s,
)

ROOT = Path(__file__).resolve().parents[1]


@dataclass
class PairResult:
    sysid: int
    sim_s: float
    stepping_wall_s: float
    speed: float  # simulated s per wall s
    t_start: float  # monotonic, the plant's first step (its stats line minus stepping_wall_s)
    t_end: float


@dataclass
class ScaleRow:
    vehicles: int
    slowest: float
    mean: float
    fastest: float
    overlap_s: float  # wall time all N pairs were stepping at once
    wall_s: float  # from the first plant's first step to the last one's last
    cpu_s: float  # all 2N processes, from the start of stepping to the last plant's exit
    cores: float  # cpu_s / wall_s
    cpu_per_exchange_us: float  # cpu_s / all plant steps
    load_before: list[float] = field(default_factory=list)
    load_after: list[float] = field(default_factory=list)
    pairs: list[PairResult] = field(default_factory=list)


def speed_row(n: int, pairs: list[PairResult], cpu_s: float, steps: int, loads) -> ScaleRow:
    """The per-N summary of its pairs (pure)."""
    speeds = [p.speed for p in pairs]
    t0, t1 = min(p.t_start for p in pairs), max(p.t_end for p in pairs)
    overlap = max(0.0, min(p.t_end for p in pairs) - max(p.t_start for p in pairs))
    wall = max(1e-9, t1 - t0)
    return ScaleRow(
        vehicles=n,
        slowest=round(min(speeds), 3),
        mean=round(sum(speeds) / len(speeds), 3),
        fastest=round(max(speeds), 3),
        overlap_s=round(overlap, 2),
        wall_s=round(wall, 2),
        cpu_s=round(cpu_s, 2),
        cores=round(cpu_s / wall, 2),
        cpu_per_exchange_us=round(1e6 * cpu_s / max(1, steps), 1),
        load_before=[round(x, 2) for x in loads[0]],
        load_after=[round(x, 2) for x in loads[1]],
        pairs=pairs,
    )


def run_n(n: int, a: argparse.Namespace, tmp: Path) -> ScaleRow:
    params = phase_params("hover", tmp)
    load_before = os.getloadavg()
    ports = [free_port() for _ in range(n)]
    aps: list[Child] = []
    plants: list[Child] = []
    try:
        for i, port in enumerate(ports):
            args = autopilot_args(port, a.rate, tmp / f"timing{i}.json", None, None)
            args += ["--gcs", "none", "--api", "none", "--sysid", str(i + 1),
                     "--params", str(params)]  # fmt: skip
            if a.zenoh:
                args += ["--zenoh-listen", f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"]
            else:
                args.append("--no-zenoh")
            aps.append(Child(args))
        for ap in aps:
            ap.wait_line("autopilot: sysid", 120.0)
        for i, port in enumerate(ports):
            pa = [*plant_args(port, "hover", a.rate, i), "--duration", f"{a.duration:g}",
                  "--speed-factor", "max"]  # fmt: skip
            plants.append(Child(pa))
        for p in plants:
            p.wait_line("simplant: link", 60.0)
        c0 = {c.p.pid: proc_cpu_s(c.p.pid) for c in (*aps, *plants)}
        cpu = 0.0
        for p in plants:  # they stop by themselves after --duration simulated seconds
            life, _ = p.stop_and_reap(max(120.0, 30.0 * a.duration * n), signal_first=False)
            cpu += life - c0[p.p.pid]
        for ap in aps:
            cpu += proc_cpu_s(ap.p.pid) - c0[ap.p.pid]
    finally:
        for ap in aps:
            ap.stop_and_reap()
        for c in (*plants, *aps):
            c.kill()
    pairs, steps = [], 0
    for i, p in enumerate(plants):
        line = p.line("simplant: stats ")
        if p.p.returncode != 0 or line is None:
            raise RuntimeError(f"simplant {i} failed ({p.p.returncode}):\n{p.output[-3000:]}")
        st = json.loads(line)
        t_end = next(t for t, ln in p.lines if ln.startswith("simplant: stats "))
        sim_s = st["steps"] / a.rate
        wall = float(st["stepping_wall_s"])
        steps += st["steps"]
        pairs.append(PairResult(i + 1, round(sim_s, 3), round(wall, 3), round(sim_s / wall, 3),
                                t_end - wall, t_end))  # fmt: skip
    return speed_row(n, pairs, cpu, steps, (load_before, os.getloadavg()))


def table(rows: list[ScaleRow]) -> str:
    head = ("| N | slowest x | mean x | fastest x | all stepping s | CPU cores | "
            "CPU us/exchange | load 1 min before, after |")  # fmt: skip
    lines = [head, "|" + "---|" * 8]
    for r in rows:
        lines.append(
            f"| {r.vehicles} | {r.slowest:.2f} | {r.mean:.2f} | {r.fastest:.2f} | "
            f"{r.overlap_s:.1f} of {r.wall_s:.1f} | {r.cores:.2f} | {r.cpu_per_exchange_us:.0f} | "
            f"{r.load_before[0]:.2f}, {r.load_after[0]:.2f} |"
        )
    return "\n".join(lines)


def _commit() -> str:
    try:
        r = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                           capture_output=True, text=True, timeout=10)  # fmt: skip
        return r.stdout.strip() or "unknown"
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--max", type=int, default=6, help="most vehicles to try (6)")
    ap.add_argument("--duration", type=float, default=10.0, help="simulated s per pair (10)")
    ap.add_argument("--rate", type=float, default=500.0, help="lockstep rate, Hz (500)")
    ap.add_argument("--no-zenoh", dest="zenoh", action="store_false", help="telemetry off")
    ap.add_argument("--json", type=Path, default=ROOT / "results" / "bench" / "scale.json")
    a = ap.parse_args(argv)
    rows: list[ScaleRow] = []
    print(f"lockstep at {a.rate:g} Hz, {a.duration:g} simulated s per pair, zenoh "
          f"{'on' if a.zenoh else 'off'}, {os.cpu_count()} CPUs, commit {_commit()}")  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="bench_scale_") as d:
        for n in range(1, a.max + 1):
            t = time.monotonic()
            row = run_n(n, a, Path(d))
            rows.append(row)
            print(f"N={n}: slowest {row.slowest:.2f}x, mean {row.mean:.2f}x, "
                  f"{row.cores:.2f} cores, {row.cpu_per_exchange_us:.0f} us CPU/exchange, "
                  f"load {row.load_after[0]:.2f} ({time.monotonic() - t:.0f} s)",
                  flush=True)  # fmt: skip
            if row.slowest < 1.0:
                break
    rt = [r.vehicles for r in rows if r.slowest >= 1.0]
    report = {
        "commit": _commit(),
        "rate_hz": a.rate,
        "duration_s": a.duration,
        "zenoh": a.zenoh,
        "cpus": os.cpu_count(),
        "max_vehicles_at_real_time": max(rt) if rt else 0,
        "rows": [asdict(r) for r in rows],
    }
    a.json.parent.mkdir(parents=True, exist_ok=True)
    a.json.write_text(json.dumps(report, indent=2) + "\n")
    print(table(rows))
    print(
        f"at least 1x for every pair up to N = {report['max_vehicles_at_real_time']}; "
        f"written {a.json}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
