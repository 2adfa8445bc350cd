"""`gs param ...`: the parameter protocol (list, get, set, save, load)."""

from __future__ import annotations

import fnmatch
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from groundstation.cli.app import NEGATIVE_NUMBERS_OK, fail, out, param_app, with_link
from groundstation.link import GsError, VehicleLink


def name_matches(name: str, pattern: str) -> bool:
    """Case-insensitive: a glob (`*`, `?`, `[...]`) matches the whole name (fnmatch, as
    `param show MPC*` in PX4's shell), any other pattern is a substring."""
    name, pattern = name.upper(), pattern.upper()
    if any(c in pattern for c in "*?["):
        return fnmatch.fnmatchcase(name, pattern)
    return pattern in name


@param_app.command("list")
def param_list(
    ctx: typer.Context,
    pattern: Annotated[
        str | None,
        typer.Argument(help="only names containing this, or matching this glob ('MPC*')"),
    ] = None,
) -> None:
    """List all parameters (PATTERN: a substring or a glob, case-insensitive), with unit,
    range and meaning when the vehicle serves its parameter metadata (MAVLink FTP)."""
    from groundstation import params

    def run(lk: VehicleLink) -> None:
        meta = params.metadata_or_none(lk)  # meaning, unit, range: from the vehicle
        ps = params.list_all(lk)
        t = (
            Table("name", "value", "unit", "range", "description")
            if meta
            else Table("name", "value")
        )
        for k, v in ps.items():
            if pattern is None or name_matches(k, pattern):
                extra = params.describe(meta.get(k)) if meta else ()
                t.add_row(k, f"{v:g}", *extra)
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
    """Set a parameter; exit 2 before sending when outside the vehicle's range (its
    metadata), exit 1 when the vehicle keeps another value."""
    from groundstation import params

    def run(lk: VehicleLink) -> None:
        # a value outside the vehicle's own range (its metadata) is refused before sending
        print(f"{name} = {params.set_(lk, name, value, params.metadata_or_none(lk)):g}")

    with_link(ctx, run)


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
