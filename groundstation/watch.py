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

from groundstation.link import GsError, VehicleLink
from groundstation.record import Recorder, TelemetrySubscriber
from quadsil import wire


@contextlib.contextmanager
def _sigterm_as_interrupt():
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


def _subscriber(opts, callback=None) -> TelemetrySubscriber:
    try:
        return TelemetrySubscriber(opts.sysid, opts.zenoh_config, opts.zenoh_connect, callback)
    except Exception as e:  # zenoh raises its own ZError types
        raise GsError(f"cannot open zenoh session: {e}") from None


def run_record(
    opts, out_prefix: Path, duration_s: float | None, zenoh: bool = True, console=None
) -> tuple[int, int]:
    """Record until duration_s, Ctrl-C or SIGTERM. Returns (MAVLink messages, samples)."""
    lk = VehicleLink(opts.link, opts.sysid, opts.timeout)
    rec = Recorder(out_prefix)
    lk.listeners.append(rec.on_mavlink)
    sub = None
    try:
        if zenoh:
            sub = _subscriber(opts, rec.on_sample)
        lk.wait_heartbeat()
        if console is not None:
            console.print(f"recording to {rec.tlog_path} and {rec.jsonl_path} (Ctrl-C stops)")
        end = math.inf if duration_s is None else time.monotonic() + duration_s
        with _sigterm_as_interrupt(), contextlib.suppress(KeyboardInterrupt):
            while time.monotonic() < end:
                lk.drain(min(0.5, end - time.monotonic()))
    finally:
        if sub is not None:
            sub.close()
        rec.close()
        lk.close()
    return rec.messages, rec.samples


# --- the live view ----------------------------------------------------------------------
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
    pos = (st.get("estimate") or {}).get("position_m")
    rpos = ref.get("position_m")
    t = Table(title="tracking (world ENU, m)", expand=False)
    for c in ("axis", "position", "reference", "error"):
        t.add_column(c, justify="right")
    for i, ax in enumerate("xyz"):
        p = pos[i] if pos and pos[i] is not None else None
        r = rpos[i] if rpos and rpos[i] is not None else None
        e = None if p is None or r is None else p - r
        t.add_row(ax, _f(p), _f(r), _f(e, 3))
    if pos and rpos and None not in pos and None not in rpos:
        t.add_row("|e|", "", ref.get("source", ""), _f(math.dist(pos, rpos), 3))
    u = Table(title="inputs (applied; limits u1 [0, 9] N, |u2..u4| <= 8)")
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


def run_watch(opts, duration_s: float | None, hz: float, console: Console) -> int:
    """Refresh at `hz` until duration_s or Ctrl-C. Returns the number of samples seen."""
    sub = _subscriber(opts)
    latest: dict[str, dict] = {}
    counts: dict[str, int] = {}
    rates: dict[str, float] = {}
    total = 0
    try:
        t0 = time.monotonic()
        end = math.inf if duration_s is None else t0 + duration_s
        # Whatever exists already (the autopilot's queryable), so the first screen is full.
        with contextlib.suppress(Exception):
            for key, doc in sub.query(f"{wire.ZENOH_PREFIX}/{opts.sysid}/*", 1.0):
                latest[key.rsplit("/", 1)[-1]] = doc
        if not latest:
            first = sub.get(min(opts.timeout, max(0.1, end - time.monotonic())))
            if first is None:
                raise GsError(
                    f"no telemetry on zenoh for sysid {opts.sysid} within {opts.timeout:g} s "
                    "(autopilot running? --zenoh-connect?)"
                )
            latest[first[0].rsplit("/", 1)[-1]] = first[1]
        with (
            _sigterm_as_interrupt(),
            contextlib.suppress(KeyboardInterrupt),
            Live(render(latest, rates), console=console, refresh_per_second=hz) as live,
        ):
            win0 = time.monotonic()
            while time.monotonic() < end:
                frame_end = min(end, time.monotonic() + 1.0 / hz)
                while True:
                    item = sub.get(max(0.0, min(0.05, frame_end - time.monotonic())))
                    if item is not None:
                        topic = item[0].rsplit("/", 1)[-1]
                        latest[topic] = item[1]
                        counts[topic] = counts.get(topic, 0) + 1
                        total += 1
                    if time.monotonic() >= frame_end:
                        break
                now = time.monotonic()
                if now - win0 >= 1.0:
                    rates = {k: v / (now - win0) for k, v in counts.items()}
                    counts, win0 = {}, now
                live.update(render(latest, rates))
    finally:
        sub.close()
    return total
