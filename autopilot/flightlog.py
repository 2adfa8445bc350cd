"""The onboard flight log: one ULog (.ulg) per armed flight, as PX4's logger writes by default.

Contract: `FlightLog(log_dir).on_tick(ap)` is called once per control tick, after the inputs are
on the wire (`Autopilot.on_tick`). At arming it opens `log_dir/<UTC date>/<UTC time>.ulg`
(PX4's layout: log/2026-12-21/12_34_56.ulg), at disarm it closes it; meanwhile, at `rate_hz`
(of autopilot time), it logs

- `vehicle_state`: the estimate (world ENU m, m/s; ZYX Euler rad; body FLU rad/s), estimate_ok;
- `reference`: the flight logic's setpoint (ENU m, m/s, m/s^2, yaw rad), valid (motors on);
- `actuator_inputs`: u commanded and u applied (thrust N, moments N m, the paper's u1..u4);
- `controller_internals`: every signal of the controller's `internals` (observer estimates,
  network weight norms, auxiliary states...), flattened: `name` or `name_0..name_k`;
- `vehicle_status`: armed, PX4 custom_mode, landed_state (on change and at 1 Hz);
- `timing`: the tick's wall-clock time and period, deadline misses, control ticks;

plus the parameters at arming ('P' messages) and the flight's STATUSTEXT-like events are left
to the STATUSTEXT stream. Timestamps are the autopilot clock in microseconds (simulation time
in lockstep), so a lockstep log has the simulation's time base.

Off the hot path: samples are packed (struct, a few us) into memory, and whole chunks are
written by a daemon thread; the loop never waits on the disk. A disk error closes the log and
is reported once (`error`), the flight goes on.
"""

from __future__ import annotations

import copy
import math
import queue
import re
import sys
import threading
import time
from collections.abc import Collection
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from autopilot.types import Reference
from autopilot.ulog import LOG_INFO, Topic, ULogWriter
from quadsil import px4modes

FLUSH_BYTES = 32_768
FLUSH_S = 0.5  # at most this much wall time of samples stays in memory


def log_path(log_dir: Path, when: datetime, taken: Collection[Path] = ()) -> Path:
    """PX4's layout: <dir>/<YYYY-MM-DD>/<HH_MM_SS>.ulg (UTC), _1, _2... if taken: on disk,
    or in `taken` (names already handed out whose writer thread has not created the file
    yet: two flights in one wall second, as lockstep flies them, got the same name)."""
    folder = log_dir / when.strftime("%Y-%m-%d")
    stem = when.strftime("%H_%M_%S")
    p, k = folder / f"{stem}.ulg", 0
    while p.exists() or p in taken:
        k += 1
        p = folder / f"{stem}_{k}.ulg"
    return p


def _flat_internals(internals: dict[str, Any]) -> list[tuple[str, str, int]]:
    """(key, field name, length) per internal signal: scalars 0, tuples their length."""
    out = []
    for k, v in internals.items():
        n = len(v) if isinstance(v, tuple | list) else 0
        out.append((k, re.sub(r"\W", "_", k), n))
    return out


class _Writer(threading.Thread):
    """Appends chunks to one file; None closes it."""

    def __init__(self, path: Path) -> None:
        super().__init__(name=f"ulog {path.name}", daemon=True)
        self.path = path
        self.q: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
        self.error: str | None = None
        self.written = 0

    def run(self) -> None:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with self.path.open("wb") as f:
                while (chunk := self.q.get()) is not None:
                    f.write(chunk)
                    f.flush()  # what is listed over MAVLink is what is on disk
                    self.written += len(chunk)
        except OSError as e:
            self.error = f"flight log {self.path}: {e}"
            while self.q.get() is not None:  # drain: the loop keeps handing chunks over
                pass


class FlightLog:
    """Opens a ULog at arming, closes it at disarm (see the module docstring)."""

    def __init__(
        self,
        log_dir: Path,
        rate_hz: float = 100.0,
        params: Any = None,
        info: dict[str, str] | None = None,
    ) -> None:
        self.log_dir = Path(log_dir)
        self.period_s = 1.0 / rate_hz if rate_hz > 0 else 0.0
        self.params = params  # a ParamStore (name -> value, table) or None
        self.info = info or {}
        self.current: Path | None = None
        self.closed: list[Path] = []
        self.error: str | None = None
        self._writer: _Writer | None = None
        self._buf = bytearray()
        self._flushed_wall = 0.0
        self._next_s = 0.0
        self._topics: dict[str, Topic] = {}
        self._internal_fields: list[tuple[str, str, int]] = []
        self._ulog: ULogWriter | None = None
        self._last_status: tuple | None = None
        self._next_status_s = 0.0
        self._last_wall: float | None = None
        self._probed: dict[type, dict[str, Any]] = {}

    # --- the tick hook ------------------------------------------------------------------------
    def on_tick(self, ap: Any) -> None:
        armed = ap.flight.armed
        if armed and self._writer is None and self.error is None:
            self._open(ap)
        elif not armed and self._writer is not None:
            self._sample(ap, force=True)
            self.close()
            return
        if self._writer is not None:
            self._sample(ap)

    def _open(self, ap: Any) -> None:
        snap = ap.snapshot()
        taken = [*self.closed, *([self.current] if self.current is not None else [])]
        self.current = log_path(self.log_dir, datetime.now(UTC), taken)
        self._writer = _Writer(self.current)
        self._writer.start()
        w = self._ulog = ULogWriter(snap.time_usec)
        self._internal_fields = _flat_internals(self._internals_for(ap, snap))
        t = self._topics = {
            "vehicle_state": w.format(
                "vehicle_state",
                [
                    ("uint64_t", "timestamp"),
                    ("float[3]", "position_enu_m"),
                    ("float[3]", "velocity_enu_mps"),
                    ("float[3]", "euler_rad"),
                    ("float[3]", "body_rate_flu_radps"),
                    ("uint8_t", "estimate_ok"),
                ],
            ),
            "reference": w.format(
                "reference",
                [
                    ("uint64_t", "timestamp"),
                    ("float[3]", "position_enu_m"),
                    ("float[3]", "velocity_enu_mps"),
                    ("float[3]", "accel_enu_mps2"),
                    ("float", "yaw_rad"),
                    ("uint8_t", "valid"),
                ],
            ),
            "actuator_inputs": w.format(
                "actuator_inputs",
                [
                    ("uint64_t", "timestamp"),
                    ("float[4]", "u_commanded"),
                    ("float[4]", "u_applied"),
                    ("uint8_t", "motors_on"),
                ],
            ),
            "vehicle_status": w.format(
                "vehicle_status",
                [
                    ("uint64_t", "timestamp"),
                    ("uint32_t", "custom_mode"),
                    ("uint8_t", "armed"),
                    ("uint8_t", "landed_state"),
                ],
            ),
            "timing": w.format(
                "timing",
                [
                    ("uint64_t", "timestamp"),
                    ("double", "wall_s"),
                    ("float", "wall_period_us"),
                    ("uint32_t", "control_ticks"),
                    ("uint32_t", "deadline_misses"),
                ],
            ),
        }
        if self._internal_fields:
            fields = [("uint64_t", "timestamp")] + [
                (f"float[{n}]" if n else "float", name) for _, name, n in self._internal_fields
            ]
            t["controller_internals"] = w.format("controller_internals", fields)
        out = bytearray(w.header())
        info = {"sys_name": "quadsil", "ver_hw": "SITL", "sys_os_name": sys.platform}
        info |= {"controller": ap.controller_name} | self.info
        for k, v in info.items():
            out += w.info(k, v)
        out += w.info("time_ref_utc", 0, "int32_t")
        for topic in t.values():
            out += w.definition(topic)
        if self.params is not None:
            for d in self.params.table:
                out += w.param(d.name, self.params.get(d.name), d.mav_type == 9)
        for topic in t.values():
            out += w.subscribe(topic)
        out += w.text(LOG_INFO, snap.time_usec, f"armed, log {self.current.name}")
        self._buf = out
        self._next_s = 0.0
        self._last_status, self._last_wall = None, None
        self._flushed_wall = time.monotonic()

    def prime(self, ap: Any) -> None:
        """Probe the controller's internals now (at start-up), not at arming: the probe
        (a deep copy and one step, ~1-5 ms) then stays out of the flight's loop."""
        self._probed[type(ap.controller)] = self._probe_internals(ap, ap.snapshot())

    def _internals_for(self, ap: Any, snap: Any) -> dict[str, Any]:
        out = ap.last_output
        if out is not None:
            return out.internals
        known = self._probed.get(type(ap.controller))
        return known if known is not None else self._probe_internals(ap, snap)

    @staticmethod
    def _probe_internals(ap: Any, snap: Any) -> dict[str, Any]:
        """The controller's internals, to declare their fields before the first sample (ULog
        formats come before the data): one step of a copy."""
        try:
            ctrl = copy.deepcopy(ap.controller)
            st = snap.state
            ref = Reference(position_m=st.position_m, yaw_rad=st.euler_rad[2])
            return ctrl.update(snap.time_usec * 1e-6, st, ref, ap.period_s).internals
        except Exception:  # a controller that cannot be probed: no internals topic
            return {}

    def _sample(self, ap: Any, force: bool = False) -> None:
        # Due? Asked of the clock first: a snapshot costs more than the check, at every tick.
        if not force and ap.time_boot_ms() * 1e-3 + 2e-3 < self._next_s:
            return  # (time_boot_ms is whole milliseconds: 2 ms of slack, then exactly)
        snap = ap.snapshot()
        t_s = snap.time_usec * 1e-6
        if not force and t_s + 1e-9 < self._next_s:
            return
        base = self._next_s or t_s  # on schedule; after a stall, from now (no catching up)
        self._next_s = max(base + self.period_s, t_s + 0.5 * self.period_s)
        w, top, us = self._ulog, self._topics, snap.time_usec
        assert w is not None
        buf = self._buf
        st = snap.state
        buf += w.data(
            top["vehicle_state"],
            (
                us,
                *st.position_m,
                *st.velocity_mps,
                *st.euler_rad,
                *st.body_rate_radps,
                int(snap.estimate_ok),
            ),
        )
        ref = snap.reference
        if ref is not None:
            buf += w.data(
                top["reference"],
                (us, *ref.position_m, *ref.velocity_mps, *ref.accel_mps2, ref.yaw_rad, 1),
            )
        else:
            buf += w.data(top["reference"], (us, *([math.nan] * 10), 0))
        co = ap.last_output
        motors = co is not None
        zero = (0.0, 0.0, 0.0, 0.0)
        buf += w.data(
            top["actuator_inputs"],
            (
                us,
                *(co.u_commanded if motors else zero),
                *(co.u_applied if motors else zero),
                int(motors),
            ),
        )
        if motors and "controller_internals" in top:
            buf += w.data(top["controller_internals"], (us, *self._internal_values(co.internals)))
        status = (px4modes.lookup(snap.mode).custom_mode, int(snap.armed), snap.landed_state)
        if status != self._last_status or t_s >= self._next_status_s or force:
            self._last_status, self._next_status_s = status, t_s + 1.0
            buf += w.data(top["vehicle_status"], (us, *status))
        now = time.monotonic()
        period = math.nan if self._last_wall is None else (now - self._last_wall) * 1e6
        self._last_wall = now
        c = ap.counters
        buf += w.data(
            top["timing"],
            (us, now, period, c.control_ticks & 0xFFFFFFFF, c.deadline_misses & 0xFFFFFFFF),
        )
        if len(buf) >= FLUSH_BYTES or now - self._flushed_wall >= FLUSH_S or force:
            self._flush(now)

    def _internal_values(self, internals: dict[str, Any]) -> list[float]:
        """The declared fields' values; a signal missing or of another length (a controller
        changed in flight) is NaN-filled, never a shifted column."""
        vals: list[float] = []
        for key, _, n in self._internal_fields:
            v = internals.get(key, math.nan)
            if n:
                seq = [float(x) for x in v][:n] if isinstance(v, tuple | list) else []
                vals += seq + [math.nan] * (n - len(seq))
            else:
                vals.append(float(v) if isinstance(v, int | float) else math.nan)
        return vals

    def _flush(self, now: float) -> None:
        wr = self._writer
        if wr is None:
            return
        self._check(wr)
        if self._buf:
            wr.q.put(bytes(self._buf))
            self._buf = bytearray()
        self._flushed_wall = now

    def _check(self, wr: _Writer) -> None:
        if wr.error is not None and self.error is None:
            self.error = wr.error
            print(f"autopilot: {wr.error}; logging stopped", file=sys.stderr, flush=True)

    def close(self, wait_s: float = 0.0) -> None:
        """Close the current log (at disarm; at exit with `wait_s` for the thread to finish)."""
        wr = self._writer
        if wr is None:
            return
        self._flush(time.monotonic())
        wr.q.put(None)
        if wait_s:
            wr.join(wait_s)
            self._check(wr)
        if self.current is not None:
            self.closed.append(self.current)
        self._writer, self.current, self._ulog = None, None, None
