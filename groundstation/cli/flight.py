"""Flying a path: offboard setpoints, trajectories (one vehicle) and formations (several)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from groundstation.cli.app import app, err, exit_codes, fail, get_opts, out, with_link
from groundstation.link import GsError, UsageError, VehicleLink


@app.command()
def offboard(
    ctx: typer.Context,
    file: Annotated[
        str, typer.Argument(help="setpoint file, '-' for stdin: 'north east up [yaw_deg] [hold_s]'")
    ] = "-",
    hold_s: Annotated[float, typer.Option("--hold", help="seconds per setpoint")] = 5.0,
    rate: Annotated[float, typer.Option(help="stream rate, Hz (>= 2)")] = 10.0,
) -> None:
    """Stream position setpoints (SET_POSITION_TARGET_LOCAL_NED) in OFFBOARD mode, then hold."""
    from groundstation import offboard as ob

    try:
        if file == "-":
            sps = ob.parse_setpoints(sys.stdin.read().splitlines())
        else:
            try:
                text = Path(file).read_text()
            except OSError as e:
                raise UsageError(f"{file}: {e.strerror}") from None
            sps = ob.parse_setpoints(text.splitlines(), file)
    except GsError as e:
        raise fail(e) from None

    def show(i: int, sp) -> None:
        out.print(f"setpoint {i + 1}/{len(sps)}: N {sp.north_m:g} E {sp.east_m:g} U {sp.up_m:g}")

    with_link(ctx, lambda lk: ob.fly(lk, sps, hold_s, rate, show))


@app.command()
def trajectory(
    ctx: typer.Context,
    name: Annotated[str, typer.Argument(help="paper, circle, helix, figure8, hover, waypoints")],
    file: Annotated[str | None, typer.Argument(help="waypoint file (for 'waypoints')")] = None,
    size: Annotated[
        float | None, typer.Option(help="radius (circle, helix) or width (figure8), m")
    ] = None,
    rate: Annotated[float | None, typer.Option(help="angular rate, rad/s")] = None,
    duration: Annotated[float | None, typer.Option(help="duration, s")] = None,
    origin: Annotated[
        tuple[float, float, float] | None,
        typer.Option(help="origin N E U, m from home [default: where the vehicle is]"),
    ] = None,
    wait: Annotated[bool, typer.Option(help="follow progress until done")] = False,
) -> None:
    """Fly a trajectory: paper, circle, helix, figure8, hover, or waypoints FILE.

    The onboard library's shapes start with MAV_CMD_USER_1 (QUADSIL_TRAJECTORY); their
    coordinates are offsets from --origin (default: where the vehicle is), and they start from
    the current state without a jump. 'waypoints FILE' uploads a mission of NAV_WAYPOINT items
    (lines 'north east up [yaw_deg]', m from home) and starts it: it is flown as one smooth
    trajectory. --wait shows a progress bar until the vehicle is back in AUTO.LOITER.
    A vehicle without MAV_CMD_USER_1 (PX4, ArduPilot) gets the shape streamed from gs as
    OFFBOARD / GUIDED setpoints: gs then runs until it is done, and prints its tracking.
    """
    from groundstation import commands, mission

    try:
        if name == "waypoints":
            if file is None:
                raise UsageError("trajectory waypoints needs a FILE")
            wps = mission.parse_waypoints(Path(file))
        else:
            req = commands.TrajectoryRequest(
                name, size, rate, duration, origin or (None, None, None)
            )
            req.params()  # validates the name before any link is opened
    except GsError as e:
        raise fail(e) from None

    def run(lk: VehicleLink) -> None:
        if name == "waypoints":
            items = wps if wps and isinstance(wps[0], mission.Item) else None
            if items is None:
                items = mission.waypoints_from_neu(wps, commands.home(lk))  # type: ignore[arg-type]
            mission.upload(lk, items)
            lk.require(
                lk.command_long(commands.MAV_CMD_MISSION_START, [0, len(items) - 1]),
                "mission start",
            )
            done_mode = "AUTO.LOITER"
        else:
            commands.start_trajectory(lk, req)
            done_mode = None
        if lk.streamer is not None:
            out.print(
                f"trajectory {name} streamed from gs (the vehicle has no onboard "
                "trajectory command): gs must run until it is done"
            )
        else:
            out.print(f"trajectory {name} started")
        if wait or lk.streamer is not None:
            follow(lk, done_mode, bar=wait)

    with_link(ctx, run)


def follow(lk: VehicleLink, done_mode: str | None, bar: bool = True) -> None:
    from rich.progress import Progress

    from groundstation import commands

    with Progress(console=err, transient=False, disable=not bar) as prog:
        task = prog.add_task("flying", total=1.0)
        commands.wait_trajectory(
            lk, max(600.0, lk.timeout_s), lambda p: prog.update(task, completed=p), done_mode
        )
    tr = lk.last_tracking
    if tr is not None:
        out.print(
            f"trajectory done (tracking error p50 {tr['p50_m']:.2f} m, p95 {tr['p95_m']:.2f} m, "
            f"max {tr['max_m']:.2f} m over {tr['n']} samples)"
        )
    else:
        out.print("trajectory done")


@app.command()
def formation(
    ctx: typer.Context,
    shape: Annotated[str, typer.Argument(help="paper, circle, helix, figure8, hover")],
    vehicles: Annotated[int, typer.Option(help="sysids 1..N", min=1, max=254)] = 3,
    spacing: Annotated[float, typer.Option(help="distance between slots, m")] = 3.0,
    layout: Annotated[str, typer.Option(help="line (along east) or grid")] = "line",
    offsets: Annotated[
        Path | None,
        typer.Option(help="file of slots, 'north east [up]' m per vehicle (instead of --layout)"),
    ] = None,
    alt: Annotated[float, typer.Option(help="formation height above vehicle 1's home, m")] = 3.0,
    size: Annotated[float | None, typer.Option(help="radius or width, m")] = None,
    rate: Annotated[float | None, typer.Option(help="angular rate, rad/s")] = None,
    duration: Annotated[float | None, typer.Option(help="duration, s")] = None,
    arm_wait: Annotated[float, typer.Option(help="retry a rejected arm for S seconds")] = 30.0,
    wait: Annotated[bool, typer.Option(help="follow every vehicle until done")] = False,
) -> None:
    """Fly SHAPE with N vehicles at once, each about its own slot (the same trajectory, offset).

    Every vehicle (sysids 1..N on the one GCS port) must be there: a missing one, or one that
    cannot arm, fails the whole command (vehicles armed by it are disarmed). Disarmed vehicles
    are armed, those on the ground take off to their slot's height; then the trajectory
    (MAV_CMD_USER_1) goes to all of them back to back, so they start together. Slots: a line
    along east centred on vehicle 1's home, a grid, or --offsets FILE (X north, Y east, Z up,
    metres).
    """
    from groundstation import formation as fm

    o = get_opts(ctx)
    try:
        req = fm.FormationRequest(
            shape, vehicles, fm.offsets_for(layout, vehicles, spacing, offsets), alt,
            size, rate, duration, arm_wait,
        )  # fmt: skip
        req.validate()
    except GsError as e:
        raise fail(e) from None
    fleet = None
    try:
        with exit_codes():
            fleet = fm.FleetLink(o.link, o.timeout, fallback=False, signing_key=o.signing_key)
            st = fm.start(fleet, req, out.print)
            for s, org in st.origins.items():
                out.print(
                    f"vehicle {s}: {shape} about N {org[0]:+.2f} E {org[1]:+.2f} U {org[2]:.2f}"
                )
            out.print(f"formation {shape} started ({vehicles} vehicles, ACKs within "
                      f"{st.ack_spread_s * 1000:.0f} ms)")  # fmt: skip
            if wait:
                shown: set[int] = set()

                def show(prog) -> None:
                    for s in sorted(prog.done - shown):
                        shown.add(s)
                        out.print(f"vehicle {s}: done")

                fm.follow(fleet, req.sysids, max(600.0, o.timeout), show)
                out.print("formation done")
    finally:
        if fleet is not None:
            fleet.close()
