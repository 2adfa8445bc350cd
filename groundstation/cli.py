"""`gs` / `groundstation`: the operator's command line.

Every command that talks to the vehicle waits for its acknowledgement and exits with 0 when
accepted, 1 when rejected or when nothing answered within --timeout, 2 on a usage error.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

import contextlib
import json
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from groundstation.link import GCS_LISTEN_DEFAULT, GsError, UsageError, VehicleLink
from quadsil import wire

out = Console()
err = Console(stderr=True)

FRAME_HELP = "X north, Y east in metres from home; Z up, metres above home"

app = typer.Typer(
    name="gs",
    help="quadsil ground station: command a MAVLink vehicle (PX4 or ArduPilot dialect, from its "
    "HEARTBEAT), record, watch and "
    "plot its flights, and run the SIL stack. Positions: " + FRAME_HELP + ".",
    no_args_is_help=True,
    add_completion=False,
    context_settings={"help_option_names": ["-h", "--help"]},
    pretty_exceptions_enable=False,
    rich_markup_mode="markdown",
)
mission_app = typer.Typer(
    help="Mission protocol: upload, download, clear, start.", rich_markup_mode="markdown"
)
param_app = typer.Typer(
    help="Parameter protocol: list, get, set, save, load.", rich_markup_mode="markdown"
)
log_app = typer.Typer(
    help="Onboard flight logs (ULog): list, download (resumable).", rich_markup_mode="markdown"
)
app.add_typer(mission_app, name="mission")
app.add_typer(param_app, name="param")
app.add_typer(log_app, name="log")


@dataclass
class Opts:
    link: str = GCS_LISTEN_DEFAULT
    sysid: int = 1
    zenoh_config: str | None = None
    zenoh_connect: list[str] = field(default_factory=list)
    timeout: float = 10.0
    signing_key: str | None = None

    def open(self) -> VehicleLink:
        lk = VehicleLink(self.link, self.sysid, self.timeout, signing_key=self.signing_key)
        lk.wait_heartbeat()
        return lk


def _opts(ctx: typer.Context) -> Opts:
    return ctx.obj if isinstance(ctx.obj, Opts) else Opts()


def fail(e: GsError) -> typer.Exit:
    err.print(f"[bold red]gs: {e}[/]", highlight=False)
    return typer.Exit(e.code)


@contextlib.contextmanager
def exit_codes() -> Iterator[None]:
    """Map a command's failures to exit codes: GsError -> its code, Ctrl-C -> 130."""
    try:
        yield
    except GsError as e:
        raise fail(e) from None
    except KeyboardInterrupt:
        err.print("gs: interrupted")
        raise typer.Exit(130) from None


def with_link(ctx: typer.Context, fn):
    """Open the link, run fn(link), map failures to exit codes, always close."""
    o = _opts(ctx)
    lk = None
    try:
        with exit_codes():
            lk = o.open()
            return fn(lk)
    finally:
        if lk is not None:
            lk.close()


@app.callback()
def main_options(
    ctx: typer.Context,
    link: Annotated[
        str,
        typer.Option(
            help="MAVLink connection (pymavlink URL). If the default port is taken by "
            "another gs, falls back to the vehicle's GCS port udpout:127.0.0.1:18570+sysid-1.",
            envvar="GS_LINK",
        ),
    ] = GCS_LISTEN_DEFAULT,
    sysid: Annotated[int, typer.Option(help="system id of the vehicle", min=1, max=254)] = 1,
    zenoh_config: Annotated[
        str | None, typer.Option(help="zenoh JSON5 config file for telemetry")
    ] = None,
    zenoh_connect: Annotated[
        list[str] | None,
        typer.Option(
            help="zenoh endpoint to connect to (repeatable) [default: tcp/127.0.0.1:7447]"
        ),
    ] = None,
    timeout: Annotated[
        float, typer.Option(help="seconds to wait for the vehicle / an acknowledgement", min=0.1)
    ] = 10.0,
    signing_key: Annotated[
        str | None,
        typer.Option(help="MAVLink 2 signing key file (32 bytes, mode 600), as the autopilot's"),
    ] = None,
) -> None:
    ctx.obj = Opts(link, sysid, zenoh_config, list(zenoh_connect or []), timeout, signing_key)


# --- vehicle commands ----------------------------------------------------------------------
@app.command()
def status(
    ctx: typer.Context,
    as_json: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
) -> None:
    """Mode, armed state, position, health and link quality."""
    from groundstation import commands

    def run(lk: VehicleLink) -> None:
        s = commands.status(lk)
        if as_json:
            print(json.dumps(s.as_dict()))
            return
        t = Table(title=f"vehicle {s.sysid}", show_header=False)
        t.add_row("mode", s.mode)
        t.add_row("armed", "[red]ARMED[/]" if s.armed else "disarmed")
        t.add_row("landed", s.landed or "?")
        t.add_row("position N E U (m)", _vec(s.position_neu_m))
        t.add_row("velocity N E U (m/s)", _vec(s.velocity_neu_mps))
        t.add_row("roll pitch yaw (deg)", _vec(s.attitude_deg, 1))
        t.add_row("health", _health(s.battery))
        t.add_row(
            "link",
            f"{s.link['url']}  {s.link['messages_per_s']} msg/s  loss {s.link['loss_pct']} %",
        )
        for text in s.texts:
            t.add_row("message", text)
        out.print(t)

    with_link(ctx, run)


def _health(h: dict | None) -> str:
    if not h:
        return "no SYS_STATUS"
    parts = []
    if h.get("voltage_v") is not None:
        parts.append(f"battery {h['voltage_v']:.1f} V")
    if h.get("remaining_pct") is not None:
        parts.append(f"{h['remaining_pct']} %")
    if "prearm_ok" in h:
        parts.append("pre-arm ok" if h["prearm_ok"] else "[yellow]pre-arm failing[/]")
    bad = h.get("unhealthy") or []
    parts.append(f"[red]unhealthy: {', '.join(bad)}[/]" if bad else "sensors ok")
    parts.append(f"load {h['load_pct']:.0f} %")
    return ", ".join(parts)


def _vec(v, digits: int = 2) -> str:
    return "?" if v is None else "  ".join(f"{x:+.{digits}f}" for x in v)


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
        dialects.check_mode_name(name)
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


NEGATIVE_NUMBERS_OK = {"ignore_unknown_options": True}  # `gs goto -5 2 3`, `param set X -1`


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
            _follow(lk, done_mode, bar=wait)

    with_link(ctx, run)


def _follow(lk: VehicleLink, done_mode: str | None, bar: bool = True) -> None:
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

    o = _opts(ctx)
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


# --- missions ----------------------------------------------------------------------------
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
            _follow(lk, None)

    with_link(ctx, run)


# --- parameters --------------------------------------------------------------------------
@param_app.command("list")
def param_list(
    ctx: typer.Context,
    pattern: Annotated[str | None, typer.Argument(help="only names containing this")] = None,
) -> None:
    """List all parameters."""
    from groundstation import params

    def run(lk: VehicleLink) -> None:
        ps = params.list_all(lk)
        t = Table("name", "value")
        for k, v in ps.items():
            if pattern is None or pattern.upper() in k.upper():
                t.add_row(k, f"{v:g}")
        out.print(t)

    with_link(ctx, run)


@param_app.command("get")
def param_get(
    ctx: typer.Context,
    name: Annotated[str, typer.Argument(help="parameter name, e.g. MIS_TAKEOFF_ALT")],
) -> None:
    """Print one parameter's value."""
    from groundstation import params

    with_link(ctx, lambda lk: print(f"{name} = {params.get(lk, name):g}"))


@param_app.command("set", context_settings=NEGATIVE_NUMBERS_OK)
def param_set(
    ctx: typer.Context,
    name: Annotated[str, typer.Argument(help="parameter name (<= 16 characters)")],
    value: Annotated[float, typer.Argument(help="new value (float)")],
) -> None:
    """Set a parameter; fails (exit 1) when the vehicle keeps another value."""
    from groundstation import params

    with_link(ctx, lambda lk: print(f"{name} = {params.set_(lk, name, value):g}"))


@param_app.command("save")
def param_save(
    ctx: typer.Context, file: Annotated[Path, typer.Argument(help="file to write")]
) -> None:
    """Save all parameters to FILE (QGroundControl format)."""
    from groundstation import params

    def run(lk: VehicleLink) -> None:
        ps = params.list_all(lk)
        params.save(ps, file, lk.target_system, lk.target_component, lk.param_types)
        out.print(f"saved {len(ps)} parameter(s) to {file}")

    with_link(ctx, run)


@param_app.command("load")
def param_load(
    ctx: typer.Context, file: Annotated[Path, typer.Argument(help="parameter file to apply")]
) -> None:
    """Set every parameter in FILE (QGC format or 'NAME VALUE' lines)."""
    from groundstation import params

    try:
        params.parse_file(file)
    except GsError as e:
        raise fail(e) from None
    with_link(ctx, lambda lk: out.print(f"set {len(params.load(lk, file))} parameter(s)"))


# --- onboard logs ------------------------------------------------------------------------
@log_app.command("list")
def log_list(ctx: typer.Context) -> None:
    """The vehicle's onboard logs (LOG_REQUEST_LIST): id, size, time."""
    import datetime as dt

    from groundstation import logs

    def run(lk: VehicleLink) -> None:
        t = Table("id", "size (bytes)", "time (UTC)")
        for e in logs.list_logs(lk):
            when = dt.datetime.fromtimestamp(e.time_utc, dt.UTC).isoformat() if e.time_utc else "?"
            t.add_row(str(e.id), str(e.size_bytes), when)
        out.print(t)

    with_link(ctx, run)


@log_app.command("download")
def log_download(
    ctx: typer.Context,
    log_id: Annotated[int, typer.Argument(help="log id from `gs log list`", min=0)],
    file: Annotated[Path, typer.Argument(help="file to write (e.g. flight.ulg)")],
) -> None:
    """Download one log (LOG_REQUEST_DATA). Interrupted, it resumes where it stopped the next
    time (FILE.part and FILE.part.json); FILE appears only when complete."""
    from rich.progress import DownloadColumn, Progress, TransferSpeedColumn

    from groundstation import logs

    def run(lk: VehicleLink) -> None:
        cols = (*Progress.get_default_columns(), DownloadColumn(), TransferSpeedColumn())
        with Progress(*cols, console=err) as prog:
            task = prog.add_task(f"log {log_id}", total=None)
            got, size = logs.download(
                lk, log_id, file, lambda h, s: prog.update(task, completed=h, total=s)
            )
        out.print(f"log {log_id}: {size} bytes in {file} ({got} fetched now)")

    with_link(ctx, run)


# --- recording, watching, plotting -----------------------------------------------------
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

    o = _opts(ctx)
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
) -> None:
    """Live view of the zenoh telemetry: tracking, errors, inputs vs limits, observers, timing.

    Shows every vehicle it hears (a row per sysid; one vehicle: the full view); the global
    --sysid selects one.
    """
    from groundstation.watch import run_watch

    o = _opts(ctx)
    picked = ctx.parent is not None and ctx.parent.get_parameter_source("sysid").name != "DEFAULT"
    try:
        run_watch(o, duration, hz, out, all_vehicles=not picked, vehicles=vehicles)
    except GsError as e:
        raise fail(e) from None


@app.command()
def plot(
    log: Annotated[Path, typer.Argument(help="OUT.telemetry.jsonl (or OUT / OUT.tlog)")],
    out_dir: Annotated[
        Path | None, typer.Option("--out", help="figure folder [default: next to LOG]")
    ] = None,
) -> None:
    """Paper-style figures (PNG) and a metrics summary (JSON + table) from a recording."""
    from groundstation import plot as plot_mod

    try:
        res = plot_mod.plot_log(log, out_dir)
    except GsError as e:
        raise fail(e) from None
    out.print(plot_mod.metrics_table(res.metrics))
    for p in res.figures:
        out.print(f"figure: {p}")
    out.print(f"metrics: {res.metrics_path}")


# --- the SIL stack -------------------------------------------------------------------------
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
    plant_port: Annotated[int, typer.Option(help="HIL UDP port")] = 4560,
    gcs_port: Annotated[
        int, typer.Option(help="UDP port the autopilot sends GCS traffic to")
    ] = 14550,
    api_port: Annotated[int, typer.Option(help="MAVSDK API port, 0 = none")] = 14540,
    vehicle_gcs_port: Annotated[
        int,
        typer.Option(
            help="the autopilot's own GCS port (2nd gs) [default: 18570+sysid-1]",
            show_default=False,
        ),
    ] = 0,
    zenoh_port: Annotated[int, typer.Option(help="autopilot's zenoh TCP port")] = 7447,
    log_dir: Annotated[Path, typer.Option(help="child process logs")] = Path("runs/sitl"),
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
) -> None:
    """Start simplant + autopilot (the SIL stack) and keep them running.

    Lockstep by default (--realtime for wall-clock time). Waits until the vehicle is ready
    (heartbeat, healthy estimator), prints the endpoints; Ctrl-C stops both cleanly.
    """
    from groundstation.sitl import SitlConfig, run_sitl

    o = _opts(ctx)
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
        api_port=api_port or None,
        gcs_bind_port=vehicle_gcs_port or None,
        zenoh_port=zenoh_port,
        log_dir=log_dir,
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

    o = _opts(ctx)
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
    rate: Annotated[float, typer.Option(help="HIL and control rate, Hz")] = 500.0,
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
) -> None:
    """Latency/jitter benchmark of simplant + autopilot (docs/timing.md), or a --soak.

    Two phases (hover, the paper's trajectory), each a fresh pair of processes; writes the
    JSON, a text table and a histogram PNG (same stem). --lockstep reports the speed factor.
    --soak: one pair for --duration, flying circle and figure-8 back to back; writes
    soak.json/.txt/.png (RSS and period-error p99 against time, a verdict).
    """
    from groundstation import bench as b

    req = b.BenchRequest(
        rate_hz=rate,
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


def main() -> None:
    app()


if __name__ == "__main__":
    main()
