"""`gs watch` (a live terminal view of the zenoh telemetry) and `gs record` (the loop).

Both use zenoh for the telemetry, so any number of them can run beside a commanding `gs`
(zenoh fans out to every subscriber); `gs record` also holds a MAVLink link.
"""

from __future__ import annotations

import contextlib
import math
import signal
import time
from pathlib import Path

from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

from groundstation import userframe
from groundstation.link import GsError, NoVehicle, VehicleLink
from groundstation.record import Recorder, TelemetrySubscriber
from quadsil import frames, wire


@contextlib.contextmanager
def sigterm_as_interrupt():
    """SIGTERM ends the loop like Ctrl-C does, so files are closed cleanly."""

    def handler(signum, frame):
        raise KeyboardInterrupt

    try:
        old = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _subscriber(opts, callback=None, sysid=None, connect=None) -> TelemetrySubscriber:
    """sysid "*": every vehicle's keys (quadsil/*/**)."""
    sysid = opts.sysid if sysid is None else sysid
    connect = opts.zenoh_connect if connect is None else connect
    try:
        return TelemetrySubscriber(sysid, opts.zenoh_config, connect, callback)
    except Exception as e:  # zenoh raises its own ZError types
        raise GsError(f"cannot open zenoh session: {e}") from None


def run_record(
    opts, out_prefix: Path, duration_s: float | None, zenoh: bool = True, console=None
) -> tuple[int, int]:
    """Record until duration_s, Ctrl-C or SIGTERM. Returns (MAVLink messages, samples)."""
    lk = VehicleLink(opts.link, opts.sysid, opts.timeout)
    rec = Recorder(out_prefix, telemetry=zenoh)
    lk.listeners.append(rec.on_mavlink)
    sub = None
    try:
        if zenoh:
            sub = _subscriber(opts, rec.on_sample)
        lk.wait_heartbeat()
        if console is not None:
            to = " and ".join(str(p) for p in (rec.tlog_path, rec.jsonl_path) if p)
            console.print(f"recording to {to} (Ctrl-C stops)")
        end = math.inf if duration_s is None else time.monotonic() + duration_s
        with sigterm_as_interrupt(), contextlib.suppress(KeyboardInterrupt):
            while time.monotonic() < end:
                lk.drain(min(0.5, end - time.monotonic()))
    finally:
        if sub is not None:
            sub.close()
        rec.close()
        lk.close()
    return rec.messages, rec.samples


# --- the live view ----------------------------------------------------------------------
# Wall-clock ages (gs is a viewer: links to the outside world live on the wall clock). The
# slowest topic, `status`, comes at 2 Hz: 2 s without any sample is four missed ones.
STALE_S = 2.0
AGE_OUT_S = 10.0  # a vehicle silent this long leaves the view (zenoh's own lease is 10 s)


def _stale_text(age_s: float | None) -> Text | None:
    if age_s is None or age_s < STALE_S:
        return None
    return Text(f"STALE: no telemetry for {age_s:.1f} s (vehicle gone?)", style="bold red")


def _f(v, digits: int = 2) -> str:
    if v is None:
        return "-"
    if isinstance(v, list):
        return " ".join(_f(x, digits) for x in v)
    try:
        return f"{float(v):+.{digits}f}"
    except (TypeError, ValueError):
        return str(v)


def _bar(value: float | None, limit: float, lo: float | None = None, width: int = 16) -> Text:
    """A gauge of value within [lo, limit] (lo default -limit), red when at the limit."""
    lo = -limit if lo is None else lo
    if value is None or not math.isfinite(value):
        return Text("-")
    frac = (min(max(value, lo), limit) - lo) / (limit - lo)
    n = round(frac * width)
    style = "red" if value >= limit - 1e-9 or value <= lo + 1e-9 else "green"
    return Text("[" + "#" * n + "." * (width - n) + "]", style=style)


def render(latest: dict[str, dict], rates: dict[str, float]) -> Group:
    st = latest.get("state", {})
    ref = latest.get("reference", {})
    ctl = latest.get("control", {})
    obs = latest.get("observer", {})
    tim = latest.get("timing", {})
    sts = latest.get("status", {})
    head = Text(
        f"t = {_f(st.get('t_s'), 2)} s   mode {sts.get('mode', '?')}   "
        f"{'ARMED' if sts.get('armed') else 'disarmed'}   failsafe {sts.get('failsafe') or '-'}   "
        f"estimator {st.get('estimator', '?')} "
        f"{'ok' if sts.get('estimator_healthy') else 'NOT HEALTHY'}   "
        f"{'lockstep' if sts.get('lockstep') else 'real time'}",
        style="bold",
    )
    frame, home = view_frame(sts)
    pos = _neu((st.get("estimate") or {}).get("position_m"), home)
    rpos = _neu(ref.get("position_m"), home)
    t = Table(title=f"tracking ({frame}, m)", expand=False)
    for c in ("axis", "position", "reference", "error"):
        t.add_column(c, justify="right")
    for i, ax in enumerate("NEU"):
        p = pos[i] if pos and pos[i] is not None else None
        r = rpos[i] if rpos and rpos[i] is not None else None
        e = None if p is None or r is None else p - r
        t.add_row(ax, _f(p), _f(r), _f(e, 3))
    if pos and rpos and None not in pos and None not in rpos:
        t.add_row("|e|", "", ref.get("source", ""), _f(math.dist(pos, rpos), 3))
    u = Table(title="inputs (u1 N in [0, 9], u2..u4 N·m within ±8)")
    for c in ("input", "commanded", "applied", "gauge"):
        u.add_column(c, justify="right")
    uc = ctl.get("u_commanded") or [None] * 4
    ua = ctl.get("u_applied") or [None] * 4
    for i in range(4):
        lim = wire.THRUST_MAX_N if i == 0 else wire.MOMENT_MAX
        u.add_row(f"u{i + 1}", _f(uc[i]), _f(ua[i]), _bar(ua[i], lim, 0.0 if i == 0 else None))
    o = Table(title="observer estimates", show_header=False)
    for k, v in sorted((obs.get("signals") or {}).items()):
        o.add_row(k, _f(v, 3))
    tm = Table(title="loop timing (us)", show_header=True)
    for c in ("figure", "p50", "p99", "max"):
        tm.add_column(c, justify="right")
    for k in ("period_error_us", "sensor_to_actuator_us", "controller_us", "estimator_us"):
        d = tim.get(k) or {}
        tm.add_row(k, _f(d.get("p50"), 0), _f(d.get("p99"), 0), _f(d.get("max"), 0))
    tm.add_row("late", str(tim.get("late_iterations", "-")), "", "")
    rt = Text("samples/s: " + "  ".join(f"{k} {v:.0f}" for k, v in sorted(rates.items())))
    return Group(head, t, u, o, tm, rt)


def view_frame(status: dict) -> tuple[str, tuple[float, float, float] | None]:
    """(the frame's name, home in local NED or None). The telemetry is world ENU from the
    local origin; a `status.home_m` (world ENU, when the autopilot publishes it) makes the
    view N E U from home, as `gs status` and every command."""
    h = status.get("home_m")
    if isinstance(h, list) and len(h) == 3 and None not in h:
        return userframe.FROM_HOME, frames.enu_to_ned(h)
    return userframe.FROM_ORIGIN, None


def _neu(p_enu, home_ned) -> list | None:
    if not p_enu or len(p_enu) != 3 or None in p_enu:
        return None
    return list(userframe.neu_from_enu(p_enu, home_ned))


# --- several vehicles --------------------------------------------------------------------
Latest = dict[int, dict[str, dict]]  # sysid -> topic -> the newest payload


def split_key(key: str) -> tuple[int, str] | None:
    """'quadsil/<sysid>/<topic>' -> (sysid, topic); None for any other key."""
    parts = key.split("/")
    if len(parts) != 3 or parts[0] != wire.ZENOH_PREFIX or not parts[1].isdigit():
        return None
    return int(parts[1]), parts[2]


def fleet_row(sysid: int, latest: dict[str, dict]) -> list[str]:
    """One vehicle's row of the fleet table (see FLEET_COLUMNS)."""
    st = latest.get("state", {})
    ref = latest.get("reference", {})
    sts = latest.get("status", {})
    ctl = latest.get("control", {})
    tim = latest.get("timing", {})
    # the reference's `source` is the mode that produced it: the mode column says it
    _, home = view_frame(sts)
    pos = _neu((st.get("estimate") or {}).get("position_m"), home)
    rpos = _neu(ref.get("position_m"), home)
    err = None
    if pos and rpos and None not in pos and None not in rpos:
        err = math.dist(pos, rpos)
    ua = ctl.get("u_applied") or [None]
    health = "-" if "estimator_healthy" not in sts else "ok" if sts["estimator_healthy"] else "BAD"
    return [
        str(sysid),
        _f(st.get("t_s"), 2),
        str(sts.get("mode", "?")),
        "ARMED" if sts.get("armed") else "disarmed",
        health,
        _f(pos, 1),
        _f(err, 3),
        _f(ua[0], 2),
        str(tim.get("late_iterations", "-")),
    ]


FLEET_COLUMNS = ("sysid", "t s", "mode", "armed", "est.", "position N E U m", "|e| m", "u1 N",
                 "late")  # fmt: skip


def render_fleet(
    latest: Latest, rates: dict[int, float], ages: dict[int, float] | None = None
) -> Group:
    """Every vehicle heard, one row per sysid (sorted), its sample rate and, when it has been
    silent for STALE_S (ages: sysid -> wall seconds since its last sample), STALE."""
    ages = ages or {}
    frames_seen = {view_frame(v.get("status", {}))[0] for v in latest.values()}
    t = Table(title=f"{len(latest)} vehicles ({' / '.join(sorted(frames_seen))}, each its own)")
    for c in (*FLEET_COLUMNS, "msg/s", "link"):
        t.add_column(c, justify="right")
    for sysid in sorted(latest):
        stale = _stale_text(ages.get(sysid))
        link = Text(f"STALE {ages[sysid]:.0f} s", style="bold red") if stale else Text("ok")
        t.add_row(*fleet_row(sysid, latest[sysid]), f"{rates.get(sysid, 0.0):.0f}", link)
    return Group(t)


def render_any(
    latest: Latest, rates: dict[int, dict[str, float]], ages: dict[int, float] | None = None
) -> Group:
    """One vehicle: the full view (with its sysid, and a STALE line when silent); several:
    the fleet table; none left (all aged out): a line saying so."""
    ages = ages or {}
    if not latest:
        return Group(Text(f"no vehicle heard for {AGE_OUT_S:g} s or more (waiting)", "bold red"))
    if len(latest) == 1:
        ((sysid, one),) = latest.items()
        parts = [Text(f"vehicle {sysid}", style="bold")]
        stale = _stale_text(ages.get(sysid))
        if stale is not None:
            parts.append(stale)
        return Group(*parts, render(one, rates.get(sysid, {})))
    return render_fleet(latest, {s: sum(r.values()) for s, r in rates.items()}, ages)


def age_out(latest: Latest, seen: dict[int, float], now: float) -> dict[int, float]:
    """Drop the vehicles silent for AGE_OUT_S (seen: sysid -> wall time of its last sample);
    returns the ages of those left."""
    for sysid in [s for s, t in seen.items() if now - t >= AGE_OUT_S]:
        latest.pop(sysid, None)
        seen.pop(sysid)
    return {s: now - t for s, t in seen.items()}


def watch_endpoints(opts, vehicles: int) -> list[str]:
    """--zenoh-connect as given; else the N autopilots' default ports 7447 + i."""
    if opts.zenoh_connect or opts.zenoh_config or vehicles <= 1:
        return list(opts.zenoh_connect)
    host, port = wire.ZENOH_ENDPOINT.rsplit(":", 1)
    return [f"{host}:{int(port) + i}" for i in range(vehicles)]


# `gs watch` without a source: zenoh this long (or --timeout if shorter), then MAVLink. The
# autopilot's queryable answers at once and `status` comes at 2 Hz: 2 s of silence is no
# quadsil autopilot (PX4, ArduPilot), and a quadsil watch never opens a MAVLink link.
ZENOH_FIRST_S = 2.0
SOURCES = ("auto", "zenoh", "mavlink")


def run_watch(
    opts,
    duration_s: float | None,
    hz: float,
    console: Console,
    all_vehicles: bool = False,
    vehicles: int = 1,
    source: str = "zenoh",
) -> int:
    """Refresh at `hz` until duration_s or Ctrl-C. Returns the number of samples (zenoh) or
    messages (MAVLink) seen. all_vehicles: every sysid heard (else only opts.sysid).
    source: "zenoh" (quadsil's telemetry), "mavlink" (the standard messages, on opts' link:
    groundstation.watch_mavlink), "auto" (zenoh, else MAVLink after ZENOH_FIRST_S)."""
    if source == "mavlink":
        return _mavlink_view(opts, duration_s, hz, console)
    which = "*" if all_vehicles else str(opts.sysid)
    sub: TelemetrySubscriber | None = _subscriber(
        opts, sysid=which, connect=watch_endpoints(opts, vehicles)
    )
    latest: Latest = {}
    seen: dict[int, float] = {}  # sysid -> wall time of its last sample
    counts: dict[int, dict[str, int]] = {}
    rates: dict[int, dict[str, float]] = {}
    total = 0

    def put(key: str, doc: dict) -> bool:
        k = split_key(key)
        if k is None:
            return False
        latest.setdefault(k[0], {})[k[1]] = doc
        seen[k[0]] = time.monotonic()
        return True

    try:
        t0 = time.monotonic()
        end = math.inf if duration_s is None else t0 + duration_s
        # One deadline for the first sample (the query and the wait after it), so the
        # message below states the wait that really happened.
        first_by = min(
            end, t0 + (min(opts.timeout, ZENOH_FIRST_S) if source == "auto" else opts.timeout)
        )
        # Whatever exists already (the autopilot's queryable), so the first screen is full.
        with contextlib.suppress(Exception):
            for key, doc in sub.query(f"{wire.ZENOH_PREFIX}/{which}/*", min(1.0, opts.timeout)):
                put(key, doc)
        while not latest and time.monotonic() < first_by:
            item = sub.get(max(0.01, first_by - time.monotonic()))
            if item is not None:
                put(*item)
        if not latest:
            who = "any vehicle" if all_vehicles else f"sysid {opts.sysid}"
            why = f"no telemetry on zenoh for {who} within {time.monotonic() - t0:.1f} s"
            if source != "auto":
                raise GsError(f"{why} (autopilot running? --zenoh-connect?)")
            sub.close()
            sub = None
            rest = None if duration_s is None else max(0.0, end - time.monotonic())
            try:
                return _mavlink_view(opts, rest, hz, console, why)
            except NoVehicle as e:
                raise GsError(f"{why}, and {e}") from None
        with (
            sigterm_as_interrupt(),
            contextlib.suppress(KeyboardInterrupt),
            Live(render_any(latest, rates, {}), console=console, refresh_per_second=hz) as live,
        ):
            win0 = time.monotonic()
            while time.monotonic() < end:
                frame_end = min(end, time.monotonic() + 1.0 / hz)
                while True:
                    item = sub.get(max(0.0, min(0.05, frame_end - time.monotonic())))
                    if item is not None and put(*item):
                        sysid, topic = split_key(item[0])  # type: ignore[misc]
                        c = counts.setdefault(sysid, {})
                        c[topic] = c.get(topic, 0) + 1
                        total += 1
                    if time.monotonic() >= frame_end:
                        break
                now = time.monotonic()
                if now - win0 >= 1.0:
                    rates = {s: {k: v / (now - win0) for k, v in c.items()}
                             for s, c in counts.items()}  # fmt: skip
                    counts, win0 = {}, now
                ages = age_out(latest, seen, now)
                live.update(render_any(latest, rates, ages))
    finally:
        if sub is not None:
            sub.close()
    return total


def _mavlink_view(opts, duration_s: float | None, hz: float, console, why: str = "") -> int:
    from groundstation.watch_mavlink import run_watch_mavlink

    lk = opts.open()  # NoVehicle without a heartbeat within --timeout
    try:
        if why:
            console.print(f"{why}: the MAVLink view of {lk.url}")
        return run_watch_mavlink(lk, duration_s, hz, console)
    finally:
        lk.close()
