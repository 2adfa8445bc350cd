"""The benchmark report: figures over the phases, targets, the floor and its verdicts, the
text table and the histogram figure."""


from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

from groundstation.bench import floor as benchfloor
from groundstation.bench.histograms import FIGURES, merge_figure, merge_plant
from groundstation.bench.phases import PHASES, BenchConfig, PhaseResult, run_phase
from groundstation.link import UsageError

TARGETS_US = (
    ("period_error_us", "p99", 200.0),
    ("period_error_us", "max", 2000.0),
    ("sensor_to_actuator_us", "p50", 300.0),
    ("sensor_to_actuator_us", "p99", 1000.0),
)




# --------------------------------------------------------------------------------------------
# the report
# --------------------------------------------------------------------------------------------
def round_figures(d: dict) -> dict:
    return {k: (round(v, 1) if isinstance(v, float) else v) for k, v in d.items()}


def autopilot_figures(timings: list[dict]) -> dict[str, dict]:
    """Each autopilot figure over several --timing-json reports (summed histograms)."""
    return {
        f: round_figures(merge_figure([(t["histograms"][f], t[f]) for t in timings]))
        for f in FIGURES
    }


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
    rep["round_trip_us"] = round_figures(merge_plant([p.plant["round_trip_us"] for p in phases]))
    if not cfg.lockstep:
        rep["plant_step_lag_us"] = round_figures(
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
            **{f: round_figures(p.autopilot[f]) for f in FIGURES},
            "round_trip_us": round_figures(p.plant["round_trip_us"]),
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
        "the machine's floor, same window (groundstation.bench.floor; docs/timing.md):",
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


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_histograms(phases: list[PhaseResult], rep: dict, path: Path) -> None:
    plt = pyplot()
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
