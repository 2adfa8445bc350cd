"""`gs watch` from MAVLink alone: the live view of a vehicle without quadsil's zenoh telemetry
(PX4, ArduPilot), and the `gs status` table it shares.

Contract: `status_table(status, gps)` renders a `commands.Status` (what `gs status` prints,
one row a quantity); `run_watch_mavlink(link, duration_s, hz, console)` refreshes that table
at `hz` from the standard messages the vehicle streams (HEARTBEAT: mode and arming,
EXTENDED_SYS_STATE: landed, LOCAL_POSITION_NED from HOME_POSITION: N E U, ATTITUDE,
SYS_STATUS: battery and health, GPS_RAW_INT, STATUSTEXT) until `duration_s` or Ctrl-C, with a
STALE line when the heartbeat stops (wall clock, as the zenoh view's).
"""

from __future__ import annotations

import collections
import contextlib
import math
import time

from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

from groundstation import commands
from groundstation.link import VehicleLink

STALE_S = 2.0  # two heartbeats missed (1 Hz)
GPS_FIX = {0: "no gps", 1: "no fix", 2: "2D", 3: "3D", 4: "DGPS", 5: "RTK float", 6: "RTK fixed"}


def vec(v, digits: int = 2) -> str:
    return "?" if v is None else "  ".join(f"{x:+.{digits}f}" for x in v)


def health_text(h: dict | None) -> str:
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


def gps_text(m) -> str | None:
    """GPS_RAW_INT -> 'fix 3D, 10 satellites' (None without one)."""
    if m is None:
        return None
    sats = "?" if m.satellites_visible == 255 else str(m.satellites_visible)
    return f"fix {GPS_FIX.get(m.fix_type, str(m.fix_type))}, {sats} satellites"


def status_table(s: commands.Status, gps: str | None = None, title: str | None = None) -> Table:
    t = Table(title=f"vehicle {s.sysid}" if title is None else title or None, show_header=False)
    t.add_row("mode", s.mode)
    t.add_row("armed", "[red]ARMED[/]" if s.armed else "disarmed")
    t.add_row("landed", s.landed or "?")
    t.add_row(f"position {s.position_frame} (m)", vec(s.position_neu_m))
    t.add_row("velocity N E U (m/s)", vec(s.velocity_neu_mps))
    t.add_row("roll pitch heading (deg)", vec(s.attitude_deg, 1))
    t.add_row("health", health_text(s.battery))
    if gps is not None:
        t.add_row("gps", gps)
    t.add_row(
        "link", f"{s.link['url']}  {s.link['messages_per_s']} msg/s  loss {s.link['loss_pct']} %"
    )
    for text in s.texts:
        t.add_row("message", text)
    return t


def render(s: commands.Status, gps: str | None, heartbeat_age_s: float | None) -> Group:
    parts: list = [Text(f"vehicle {s.sysid} ({s.autopilot}, MAVLink view)", style="bold")]
    if heartbeat_age_s is not None and heartbeat_age_s >= STALE_S:
        parts.append(
            Text(f"STALE: no heartbeat for {heartbeat_age_s:.1f} s (vehicle gone?)", "bold red")
        )
    return Group(*parts, status_table(s, gps, title=""))  # the line above says which


def run_watch_mavlink(
    link: VehicleLink, duration_s: float | None, hz: float, console: Console
) -> int:
    """The live MAVLink view until duration_s or Ctrl-C (the caller has the heartbeat).
    Returns the number of messages received meanwhile."""
    from groundstation.watch import sigterm_as_interrupt

    n_start = link.received
    marks = collections.deque([(time.monotonic(), link.received)])  # the last second's
    s = commands.summarise(link, 1.0, 0, ask_home=False)
    asked_home = False  # HOME_POSITION: asked for once, when positions come and it did not
    end = math.inf if duration_s is None else time.monotonic() + duration_s

    def view() -> Group:
        seen = link.last_wall.get("HEARTBEAT")
        age = None if seen is None else time.monotonic() - seen
        return render(s, gps_text(link.last.get("GPS_RAW_INT")), age)

    with (
        sigterm_as_interrupt(),
        contextlib.suppress(KeyboardInterrupt),
        Live(view(), console=console, refresh_per_second=hz) as live,
    ):
        while time.monotonic() < end:
            link.drain(max(0.0, min(1.0 / hz, end - time.monotonic())))
            now = time.monotonic()
            marks.append((now, link.received))
            while len(marks) > 2 and now - marks[1][0] >= 1.0:
                marks.popleft()
            ask = not asked_home and "LOCAL_POSITION_NED" in link.last
            asked_home |= ask
            s = commands.summarise(
                link, now - marks[0][0], link.received - marks[0][1], ask_home=ask
            )
            live.update(view())
    return link.received - n_start
