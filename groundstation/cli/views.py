"""Views of a flight: record (tlog + zenoh telemetry), watch (live), plot (figures, metrics)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from groundstation.cli.app import app, err, fail, get_opts, out
from groundstation.link import GsError, UsageError


@app.command()
def record(
    ctx: typer.Context,
    out_prefix: Annotated[
        Path, typer.Argument(metavar="OUT", help="writes OUT.tlog and OUT.telemetry.jsonl")
    ],
    duration: Annotated[float | None, typer.Option(help="stop after this many seconds")] = None,
    zenoh: Annotated[bool, typer.Option(help="also record the zenoh telemetry")] = True,
) -> None:
    """Record the flight: OUT.tlog (MAVLink) and OUT.telemetry.jsonl (zenoh).

    Runs until Ctrl-C, SIGTERM or --duration; both files are flushed every 0.5 s.
    """
    from groundstation.watch import run_record

    o = get_opts(ctx)
    try:
        n = run_record(o, out_prefix, duration, zenoh=zenoh, console=err)
    except GsError as e:
        raise fail(e) from None
    out.print(f"recorded {n[0]} MAVLink messages, {n[1]} telemetry samples to {out_prefix}.*")


@app.command()
def watch(
    ctx: typer.Context,
    duration: Annotated[float | None, typer.Option(help="stop after this many seconds")] = None,
    hz: Annotated[float, typer.Option(help="screen refresh rate")] = 4.0,
    vehicles: Annotated[
        int,
        typer.Option(
            help="connect to the zenoh ports of N vehicles, 7447+i (gs sitl --vehicles N), "
            "unless --zenoh-connect is given",
            min=1,
            max=64,
        ),
    ] = 1,
    source: Annotated[
        str,
        typer.Option(
            help="auto: quadsil's zenoh telemetry, else (none within 2 s: PX4, ArduPilot) the "
            "MAVLink view on --link; zenoh; mavlink"
        ),
    ] = "auto",
) -> None:
    """Live view of the zenoh telemetry: tracking, errors, inputs vs limits, observers, timing.

    Shows every vehicle it hears (a row per sysid; one vehicle: the full view); the global
    --sysid selects one. A vehicle without zenoh telemetry (PX4, ArduPilot): the MAVLink view
    (mode, armed, landed, position from home, attitude, battery, GPS, messages) on --link.
    """
    from groundstation.watch import SOURCES, run_watch

    o = get_opts(ctx)
    if source not in SOURCES:
        raise fail(UsageError(f"--source {source!r}: one of {', '.join(SOURCES)}"))
    picked = ctx.parent is not None and ctx.parent.get_parameter_source("sysid").name != "DEFAULT"
    try:
        run_watch(o, duration, hz, out, all_vehicles=not picked, vehicles=vehicles, source=source)
    except GsError as e:
        raise fail(e) from None


@app.command()
def plot(
    log: Annotated[
        Path, typer.Argument(help="OUT.telemetry.jsonl (or OUT / OUT.tlog / any tlog / a .ulg)")
    ],
    out_dir: Annotated[
        Path | None, typer.Option("--out", help="figure folder [default: next to LOG]")
    ] = None,
) -> None:
    """Paper-style figures (PNG) and a metrics summary (JSON + table) from a recording, a
    tlog or an onboard ULog (PX4's, or quadsil's from `gs log download`)."""
    from groundstation import plot as plot_mod

    try:
        res = plot_mod.plot_log(log, out_dir)
    except GsError as e:
        raise fail(e) from None
    out.print(plot_mod.metrics_table(res.metrics))
    for p in res.figures:
        out.print(f"figure: {p}")
    out.print(f"metrics: {res.metrics_path}")
