"""The `gs` Typer application, its global options and the helpers every command uses.

Contract: `app` (with its `mission` and `param` groups) and `Opts`, the global options a
command reads with `get_opts(ctx)`; `with_link(ctx, fn)` opens the vehicle link, runs fn and
maps failures to exit codes (0 accepted, 1 rejected or no answer within --timeout, 2 usage
error, 130 Ctrl-C). Commands live in the sibling modules, which register on `app` here.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Annotated

import typer
from rich.console import Console

from groundstation.link import GCS_LISTEN_DEFAULT, GsError, VehicleLink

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
app.add_typer(mission_app, name="mission")
app.add_typer(param_app, name="param")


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
        try:
            lk.wait_heartbeat()
        except BaseException:
            lk.close()  # its socket: the caller never gets the link to close
            raise
        return lk


def get_opts(ctx: typer.Context) -> Opts:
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
    o = get_opts(ctx)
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
            help="MAVLink connection: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or a "
            "serial device. If the default port is taken by another gs, falls back to the "
            "vehicle's own GCS port (udpout, 127.0.0.1, 18570 + sysid - 1).",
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


NEGATIVE_NUMBERS_OK = {"ignore_unknown_options": True}  # `gs goto -5 2 3`, `param set X -1`
