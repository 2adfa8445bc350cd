"""Vehicle commands: status, arm, disarm, takeoff, land, hold, mode, goto."""

from __future__ import annotations

import json
from typing import Annotated

import typer

from groundstation.cli.app import NEGATIVE_NUMBERS_OK, app, fail, out, with_link
from groundstation.link import GsError, VehicleLink


@app.command()
def status(
    ctx: typer.Context,
    as_json: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
) -> None:
    """Mode, armed state, position, health and link quality."""
    from groundstation import commands

    def run(lk: VehicleLink) -> None:
        from groundstation.watch_mavlink import gps_text, status_table

        s = commands.status(lk)
        if as_json:
            print(json.dumps(s.as_dict()))
            return
        out.print(status_table(s, gps_text(lk.last.get("GPS_RAW_INT"))))

    with_link(ctx, run)


@app.command()
def arm(
    ctx: typer.Context,
    force: Annotated[bool, typer.Option(help="skip pre-arm checks (force code 21196)")] = False,
    wait: Annotated[
        float, typer.Option(help="retry a rejected arm for this many seconds (pre-arm checks)")
    ] = 0.0,
) -> None:
    """Arm the motors."""
    from groundstation import commands

    with_link(ctx, lambda lk: (commands.arm(lk, force, wait), out.print("armed")))


@app.command()
def disarm(
    ctx: typer.Context,
    force: Annotated[bool, typer.Option(help="disarm even in the air (force code)")] = False,
) -> None:
    """Disarm the motors (on the ground, unless --force)."""
    from groundstation import commands

    with_link(ctx, lambda lk: (commands.disarm(lk, force), out.print("disarmed")))


@app.command()
def takeoff(
    ctx: typer.Context,
    alt: Annotated[
        float | None,
        typer.Argument(help="altitude above home, m [default: the vehicle's MIS_TAKEOFF_ALT]"),
    ] = None,
    wait: Annotated[
        bool, typer.Option(help="wait until the climb is over (PX4 AUTO.LOITER, ArduPilot 95 %)")
    ] = False,
) -> None:
    """Take off (armed vehicle) and hold at ALT metres above home."""
    from groundstation import commands

    def run(lk: VehicleLink) -> None:
        commands.takeoff(lk, alt)
        out.print("takeoff accepted")
        if wait:
            commands.wait_takeoff_done(lk, max(60.0, lk.timeout_s))
            out.print("holding")

    with_link(ctx, run)


@app.command()
def land(
    ctx: typer.Context,
    wait: Annotated[bool, typer.Option(help="wait until landed and disarmed")] = False,
) -> None:
    """Land where the vehicle is."""
    from groundstation import commands

    def run(lk: VehicleLink) -> None:
        commands.land(lk)
        out.print("land accepted")
        if wait:
            commands.wait_disarmed(lk, max(120.0, lk.timeout_s))
            out.print("landed and disarmed")

    with_link(ctx, run)


@app.command()
def hold(ctx: typer.Context) -> None:
    """Hold position (AUTO.LOITER)."""
    mode(ctx, "AUTO.LOITER")


@app.command()
def mode(
    ctx: typer.Context,
    name: Annotated[
        str,
        typer.Argument(
            help="the vehicle's mode name (PX4 AUTO.LOITER, ArduPilot GUIDED...) or "
            "an alias (hold, land, rtl, mission, offboard)"
        ),
    ],
) -> None:
    """Set the flight mode (MAV_CMD_DO_SET_MODE in the vehicle's dialect: PX4 or ArduPilot).
    A mode the vehicle does not have: exit 2."""
    from groundstation import commands, dialects

    try:
        dialects.check_mode_name(name)  # known in no dialect: exit 2 before any link
    except GsError as e:
        raise fail(e) from None

    def run(lk: VehicleLink) -> None:
        commands.set_mode(lk, name)
        out.print(f"mode {commands.current_mode(lk)}")

    with_link(ctx, run)


@app.command()
def rtl(ctx: typer.Context) -> None:
    """Return to launch (PX4 AUTO.RTL, ArduPilot RTL)."""
    mode(ctx, "rtl")


@app.command(context_settings=NEGATIVE_NUMBERS_OK)
def goto(
    ctx: typer.Context,
    x: Annotated[float, typer.Argument(help="north of home, m")],
    y: Annotated[float, typer.Argument(help="east of home, m")],
    z: Annotated[float, typer.Argument(help="altitude above home, m (positive up)")],
    yaw: Annotated[float | None, typer.Option(help="heading, deg (0 north, 90 east)")] = None,
) -> None:
    """Fly to X north, Y east (m from home) at Z metres above home (MAV_CMD_DO_REPOSITION)."""
    from groundstation import commands

    with_link(ctx, lambda lk: (commands.goto(lk, x, y, z, yaw), out.print("goto accepted")))
