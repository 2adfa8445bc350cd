"""`gs log ...`: the vehicle's onboard flight logs (LOG_REQUEST_LIST / LOG_REQUEST_DATA;
groundstation/logs.py): list, and a resumable download."""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from groundstation.cli.app import app, err, out, with_link
from groundstation.link import VehicleLink

log_app = typer.Typer(
    help="Onboard flight logs (ULog): list, download (resumable).", rich_markup_mode="markdown"
)
app.add_typer(log_app, name="log")


@log_app.command("list")
def log_list(ctx: typer.Context) -> None:
    """The vehicle's onboard logs (LOG_REQUEST_LIST): id, size, time."""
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
