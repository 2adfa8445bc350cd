"""Running the SIL stack: sitl (simplant + autopilot), demo (one-command flight), bench."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from groundstation.cli.app import app, exit_codes, fail, get_opts, out
from groundstation.link import GsError, UsageError
from quadsil import wire


@app.command()
def sitl(
    ctx: typer.Context,
    realtime: Annotated[bool, typer.Option(help="real time instead of lockstep")] = False,
    speed_factor: Annotated[
        str, typer.Option(help="lockstep at F x real time, or max (PX4_SIM_SPEED_FACTOR)")
    ] = "1",
    scenario: Annotated[str, typer.Option(help="simplant scenario name or TOML")] = "hover",
    vehicle: Annotated[str | None, typer.Option(help="simplant vehicle name or TOML")] = None,
    params: Annotated[str | None, typer.Option(help="autopilot parameter TOML")] = None,
    seed: Annotated[int | None, typer.Option(help="noise/gust seed")] = None,
    plant_port: Annotated[int, typer.Option(help="HIL UDP port")] = wire.PLANT_PORT,
    gcs_port: Annotated[
        int, typer.Option(help="UDP port the autopilot sends GCS traffic to")
    ] = wire.GCS_PORT,
    gcs: Annotated[
        str | None,
        typer.Option(
            help="the autopilot's GCS link instead of UDP to --gcs-port: tcpin:HOST:PORT (gs "
            "--link tcp:HOST:PORT), tcp:HOST:PORT (gs --link tcpin:...) or "
            "serial:/dev/ttyX:BAUD (a radio: streams fit the baud rate; gs on the other end)"
        ),
    ] = None,
    api_port: Annotated[int, typer.Option(help="MAVSDK API port, 0 = none")] = wire.API_PORT,
    vehicle_gcs_port: Annotated[
        int,
        typer.Option(
            help="the autopilot's own GCS port (2nd gs) [default: 18570+sysid-1]",
            show_default=False,
        ),
    ] = 0,
    zenoh_port: Annotated[int, typer.Option(help="autopilot's zenoh TCP port")] = wire.ZENOH_PORT,
    log_dir: Annotated[Path, typer.Option(help="child process logs")] = Path("runs/sitl"),
    flight_log: Annotated[
        bool,
        typer.Option(
            help="the autopilot writes a ULog of every armed flight to LOG_DIR/log (as PX4 "
            "SITL), served to gs log list/download"
        ),
    ] = True,
    duration: Annotated[float | None, typer.Option(help="stop after this many seconds")] = None,
    vehicles: Annotated[
        int,
        typer.Option(
            help="N simplant + autopilot pairs: vehicle i gets every port + i, sysid + i, "
            "logs in LOG_DIR/i (PX4 SITL's instance layout); all send to --gcs-port",
            min=1,
            max=64,
        ),
    ] = 1,
    autopilot: Annotated[
        str,
        typer.Option(
            help="quadsil (this project's) or px4 (PX4 SITL from $QUADSIL_PEERS or "
            "../shared/peers on simplant, docs/px4.md)"
        ),
    ] = "quadsil",
    instance: Annotated[
        int, typer.Option(help="--autopilot px4: PX4's instance (ports + I)", min=0, max=9)
    ] = 1,
) -> None:
    """Start simplant + autopilot (the SIL stack) and keep them running.

    Lockstep by default (--realtime for wall-clock time). Waits until the vehicle is ready
    (heartbeat, healthy estimator), prints the endpoints; Ctrl-C stops both cleanly.
    --autopilot px4: simplant + PX4 SITL (PX4's ports for --instance, docs/px4.md).
    """
    from groundstation.sitl import SitlConfig, run_sitl

    o = get_opts(ctx)
    if autopilot not in ("quadsil", "px4"):
        raise fail(UsageError(f"--autopilot {autopilot!r}: quadsil or px4"))
    if gcs is not None and (autopilot == "px4" or vehicles > 1):
        raise fail(UsageError("--gcs: one quadsil vehicle only (PX4's links are its own)"))
    if gcs is not None and not gcs.startswith(("tcpin:", "tcp:", "serial:")):
        raise fail(UsageError(f"--gcs {gcs!r}: tcpin:HOST:PORT, tcp:HOST:PORT, "
                              "or serial:/dev/ttyX:BAUD"))  # fmt: skip
    if autopilot == "px4":
        from groundstation.sitl_px4 import sitl_command

        try:
            sitl_command(instance, realtime, scenario, seed, log_dir, duration,
                         o.timeout if o.timeout != 10.0 else 90.0, out,
                         speed_factor=speed_factor)  # fmt: skip
        except GsError as e:
            raise fail(e) from None
        return
    cfg = SitlConfig(
        lockstep=not realtime,
        speed_factor=speed_factor,
        scenario=scenario,
        vehicle=vehicle,
        params=params,
        seed=seed,
        sysid=o.sysid,
        plant_port=plant_port,
        gcs_port=gcs_port,
        gcs_link=gcs,
        api_port=api_port or None,
        gcs_bind_port=vehicle_gcs_port or None,
        zenoh_port=zenoh_port,
        log_dir=log_dir,
        flight_log=flight_log,
    )
    try:
        if vehicles > 1:
            from groundstation.sitl import run_fleet

            run_fleet(cfg, vehicles, o.timeout if o.timeout != 10.0 else 120.0, duration, out)
        else:
            run_sitl(cfg, o.timeout if o.timeout != 10.0 else 60.0, duration, out)
    except GsError as e:
        raise fail(e) from None


@app.command()
def demo(
    ctx: typer.Context,
    out_dir: Annotated[Path, typer.Option("--out", help="run folder")] = Path("runs/demo"),
    second: Annotated[
        str, typer.Option(help="second trajectory: circle, figure8, helix")
    ] = "circle",
    takeoff_alt: Annotated[float, typer.Option(help="take-off altitude, m")] = 8.0,
    realtime: Annotated[bool, typer.Option(help="real time instead of lockstep")] = False,
    speed_factor: Annotated[
        str, typer.Option(help="lockstep at F x real time, or max (as fast as it goes)")
    ] = "max",
    scenario: Annotated[
        str,
        typer.Option(
            help="'paper-ground' (the paper's disturbances, ground start) or a simplant scenario"
        ),
    ] = "paper-ground",
) -> None:
    """The one-command demo: fly the paper's trajectory and a second one in SIL.

    Starts the SIL stack, records, takes off to 8 m, flies the paper trajectory from the
    hover, then --second, lands; writes the tlog, telemetry, figures and metrics to --out
    and prints a results table.
    """
    from groundstation.demo import DemoConfig, run_demo

    o = get_opts(ctx)
    cfg = DemoConfig(
        out_dir=out_dir,
        second=second,
        takeoff_alt_m=takeoff_alt,
        realtime=realtime,
        speed_factor=speed_factor,
        scenario=scenario,
    )
    try:
        run_demo(cfg, out, timeout_s=max(o.timeout, 60.0))
    except GsError as e:
        raise fail(e) from None


@app.command()
def bench(
    rate: Annotated[
        float | None,
        typer.Option(help="HIL and control rate, Hz [default: 500; --autopilot px4/both: 250]"),
    ] = None,
    duration: Annotated[
        float | None, typer.Option(help="seconds over all phases [default: 60; --soak 600]")
    ] = None,
    lockstep: Annotated[bool, typer.Option(help="lockstep: report the speed factor")] = False,
    plant_cpu: Annotated[int | None, typer.Option(help="pin simplant to this CPU")] = None,
    autopilot_cpu: Annotated[
        int | None, typer.Option(help="pin the autopilot loop to this CPU")
    ] = None,
    priority: Annotated[
        int | None, typer.Option(help="SCHED_FIFO priority of both loops", min=1, max=99)
    ] = None,
    no_rt: Annotated[
        bool,
        typer.Option(
            "--no-rt",
            help="no pinning, normal priority [default: the plant on the first allowed CPU, "
            "the autopilot on the second, both SCHED_FIFO 50 where permitted]",
        ),
    ] = False,
    no_zenoh: Annotated[bool, typer.Option("--no-zenoh", help="no telemetry")] = False,
    json_path: Annotated[
        Path | None,
        typer.Option(
            "--json", help="report [default: results/bench/bench.json; --soak: soak.json]"
        ),
    ] = None,
    phases: Annotated[str, typer.Option(help="comma-separated: hover, trajectory")] = (
        "hover,trajectory"
    ),
    soak: Annotated[
        bool, typer.Option(help="one pair in real time, flying; RSS and deadline drift")
    ] = False,
    warmup: Annotated[float, typer.Option(help="--soak: warm-up before RSS 'start', s")] = 30.0,
    sample_every: Annotated[float, typer.Option(help="--soak: sample period, s", min=0.5)] = 10.0,
    spin_us: Annotated[
        float | None,
        typer.Option(
            help="--lockstep: both loops poll this long for the answer before sleeping "
            "[default: 300 when each is pinned to its own CPU, else 0]",
            min=0.0,
            max=wire.SPIN_MAX_US,
        ),
    ] = None,
    autopilot: Annotated[
        str,
        typer.Option(
            help="--lockstep: quadsil (the phases above), or px4 / both: the lockstep speed of "
            "PX4 SITL (and quadsil's) on the same plant, disarmed hover, one run "
            "(results/bench/speed_px4.json)"
        ),
    ] = "quadsil",
    instance: Annotated[
        int, typer.Option(help="--autopilot px4/both: PX4's instance", min=0, max=9)
    ] = 7,
) -> None:
    """Latency/jitter benchmark of simplant + autopilot (docs/timing.md), or a --soak.

    Two phases (hover, the paper's trajectory), each a fresh pair of processes; writes the
    JSON, a text table and a histogram PNG (same stem). --lockstep reports the speed factor.
    --soak: one pair for --duration, flying circle and figure-8 back to back; writes
    soak.json/.txt/.png (RSS and period-error p99 against time, a verdict).
    --lockstep --autopilot both: simulated seconds per wall second of quadsil's autopilot and
    of PX4 SITL on the same plant, side by side (docs/timing.md).
    """
    from groundstation import bench as b

    if autopilot != "quadsil":
        from groundstation.bench.px4_speed import AUTOPILOTS, SpeedConfig, run_speed_request

        with exit_codes():
            if autopilot not in AUTOPILOTS:
                raise UsageError(f"--autopilot {autopilot!r}: quadsil, px4 or both")
            if not lockstep or soak:
                raise UsageError(f"--autopilot {autopilot}: a lockstep speed run, give --lockstep")
            cfg = SpeedConfig(autopilot=autopilot, rate_hz=rate or 250.0,
                              duration_s=duration or 20.0, instance=instance)  # fmt: skip
            path = json_path or Path("results") / "bench" / "speed_px4.json"
            run_speed_request(cfg, path, lambda s: print(s, flush=True))
        return
    req = b.BenchRequest(
        rate_hz=rate or 500.0,
        duration_s=duration,
        lockstep=lockstep,
        plant_cpu=plant_cpu,
        autopilot_cpu=autopilot_cpu,
        priority=priority,
        no_rt=no_rt,
        zenoh=not no_zenoh,
        json_path=json_path,
        phases=tuple(x for x in phases.split(",") if x),
        soak=soak,
        warmup_s=warmup,
        sample_s=sample_every,
        spin_us=spin_us,
    )
    with exit_codes():
        b.run_request(req, " ".join(["gs", *sys.argv[1:]]), lambda s: print(s, flush=True))
