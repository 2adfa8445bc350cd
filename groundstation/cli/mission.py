"""`gs mission ...`: the mission protocol (upload, download, clear, start)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from groundstation.cli.app import fail, mission_app, out, with_link
from groundstation.cli.flight import follow
from groundstation.link import GsError, VehicleLink


@mission_app.command("upload")
def mission_upload(
    ctx: typer.Context, file: Annotated[Path, typer.Argument(help="waypoint or QGC WPL file")]
) -> None:
    """Upload a mission (waypoints 'north east up [yaw_deg]' from home, or QGC WPL 110)."""
    from groundstation import commands, mission

    try:
        wps = mission.parse_waypoints(file)
    except GsError as e:
        raise fail(e) from None

    def run(lk: VehicleLink) -> None:
        items = wps if isinstance(wps[0], mission.Item) else None
        if items is None:
            items = mission.waypoints_from_neu(wps, commands.home(lk))  # type: ignore[arg-type]
        mission.upload(lk, items)
        out.print(f"uploaded {len(items)} item(s)")

    with_link(ctx, run)


@mission_app.command("download")
def mission_download(
    ctx: typer.Context, file: Annotated[Path, typer.Argument(help="QGC WPL 110 file to write")]
) -> None:
    """Download the vehicle's mission to a QGC WPL 110 file."""
    from groundstation import mission

    def run(lk: VehicleLink) -> None:
        items = mission.download(lk)
        mission.write_wpl(items, file)
        out.print(f"downloaded {len(items)} item(s) to {file}")

    with_link(ctx, run)


@mission_app.command("clear")
def mission_clear(ctx: typer.Context) -> None:
    """Clear the vehicle's mission."""
    from groundstation import mission

    with_link(ctx, lambda lk: (mission.clear(lk), out.print("mission cleared")))


@mission_app.command("start")
def mission_start(
    ctx: typer.Context,
    file: Annotated[Path | None, typer.Argument(help="upload this file first")] = None,
    wait: Annotated[bool, typer.Option(help="follow progress until done")] = False,
) -> None:
    """Start the mission (MAV_CMD_MISSION_START), optionally uploading FILE first."""
    from groundstation import commands, mission

    def run(lk: VehicleLink) -> None:
        if file is not None:
            wps = mission.parse_waypoints(file)
            items = wps if isinstance(wps[0], mission.Item) else None
            if items is None:
                items = mission.waypoints_from_neu(wps, commands.home(lk))  # type: ignore[arg-type]
            mission.upload(lk, items)
        lk.require(lk.command_long(commands.MAV_CMD_MISSION_START, [0, 0]), "mission start")
        out.print("mission started")
        if wait:
            follow(lk, None)

    with_link(ctx, run)
