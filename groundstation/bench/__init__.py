"""`gs bench`: the latency/jitter benchmark of the real processes (issues 7, 19), and `--soak`.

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

The package, one module a part: `histograms` (percentiles from the documented format),
`procs` (children, /proc figures, pinning and FIFO), `phases` (one measured window and what it
flies), `floor` (the machine's own floor: the reference probe, cyclictest, steal, the verdicts;
also `python -m groundstation.bench.floor`), `report` (figures, targets, text, plots),
`soak` (the run) and `soak_report` (its figures), `request` (the command line's options).
Everything public is re-exported here.
"""

from __future__ import annotations

from groundstation.bench import floor
from groundstation.bench.histograms import (
    CLK_TCK,
    FIGURES,
    PCTS,
    histogram_percentiles,
    merge_figure,
    merge_histograms,
    merge_plant,
)
from groundstation.bench.phases import (
    PAPER_EKF_TOML,
    BenchConfig,
    PhaseResult,
    autopilot_args,
    check_exit,
    phase_params,
    plant_args,
    run_phase,
)
from groundstation.bench.procs import (
    Child,
    policy_of,
    proc_cpu_s,
    proc_ctx_switches,
    proc_status,
    recommended_sched,
    rt_permitted,
    sched_preexec,
)
from groundstation.bench.report import (
    TARGETS_US,
    autopilot_figures,
    build_report,
    figure_table,
    floor_lines,
    floor_report,
    plot_histograms,
    pyplot,
    round_figures,
    run_bench,
    targets,
    text_report,
    write_outputs,
)
from groundstation.bench.request import (
    LOCKSTEP_SPIN_US,
    BenchRequest,
    run_request,
)
from groundstation.bench.soak import (
    SoakStopped,
    TimingListener,
    run_soak,
)
from groundstation.bench.soak_report import (
    DRIFT_FACTOR,
    MEMORY_BOUND_KB_PER_10MIN,
    SoakConfig,
    SoakSample,
    TimingWindow,
    disjoint_windows,
    linear_slope,
    minute_bins,
    plot_soak,
    pooled_quantile,
    rss_summary,
    soak_report,
    soak_text,
    soak_verdict,
    window_cdf,
)

__all__ = [
    "CLK_TCK",
    "DRIFT_FACTOR",
    "FIGURES",
    "LOCKSTEP_SPIN_US",
    "MEMORY_BOUND_KB_PER_10MIN",
    "PAPER_EKF_TOML",
    "PCTS",
    "TARGETS_US",
    "BenchConfig",
    "BenchRequest",
    "Child",
    "PhaseResult",
    "SoakConfig",
    "SoakSample",
    "SoakStopped",
    "TimingListener",
    "TimingWindow",
    "autopilot_args",
    "autopilot_figures",
    "build_report",
    "check_exit",
    "disjoint_windows",
    "figure_table",
    "floor",
    "floor_lines",
    "floor_report",
    "histogram_percentiles",
    "linear_slope",
    "merge_figure",
    "merge_histograms",
    "merge_plant",
    "minute_bins",
    "phase_params",
    "plant_args",
    "plot_histograms",
    "plot_soak",
    "policy_of",
    "pooled_quantile",
    "proc_cpu_s",
    "proc_ctx_switches",
    "proc_status",
    "pyplot",
    "recommended_sched",
    "round_figures",
    "rss_summary",
    "rt_permitted",
    "run_bench",
    "run_phase",
    "run_request",
    "run_soak",
    "sched_preexec",
    "soak_report",
    "soak_text",
    "soak_verdict",
    "targets",
    "text_report",
    "window_cdf",
    "write_outputs",
]
