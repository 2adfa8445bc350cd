"""One ground-station or API endpoint: identity, streams, acknowledgements, status text.

Streams and heartbeats run on the wall clock (a ground station is a person's screen, whatever
the simulation speed); every time stamp in them is the autopilot clock (simulation time in
lockstep), as PX4 does. A link with a data rate (a telemetry radio: serial links by default)
sends PX4's radio rates scaled to fit it (autopilot/mavlink/budget.py).
"""

from __future__ import annotations

import contextlib
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from autopilot.mavlink import budget, streams
from quadsil import mav, px4modes
from quadsil.px4modes import MAV_MODE_FLAG_CUSTOM_MODE_ENABLED

MAV_TYPE_QUADROTOR = mav.MAV_TYPE_QUADROTOR
MAV_AUTOPILOT_PX4 = mav.MAV_AUTOPILOT_PX4
MAV_MODE_FLAG_SAFETY_ARMED = mav.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
MAV_MODE_FLAG_STABILIZE_ENABLED = mav.mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
MAV_MODE_FLAG_GUIDED_ENABLED = mav.mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
MAV_MODE_FLAG_AUTO_ENABLED = mav.mavlink.MAV_MODE_FLAG_AUTO_ENABLED
MAV_STATE_STANDBY = mav.MAV_STATE_STANDBY
MAV_STATE_ACTIVE = mav.MAV_STATE_ACTIVE
MAV_STATE_CRITICAL = mav.MAV_STATE_CRITICAL

MAV_RESULT_ACCEPTED = mav.MAV_RESULT_ACCEPTED
MAV_RESULT_TEMPORARILY_REJECTED = mav.MAV_RESULT_TEMPORARILY_REJECTED
MAV_RESULT_DENIED = mav.MAV_RESULT_DENIED
MAV_RESULT_UNSUPPORTED = mav.MAV_RESULT_UNSUPPORTED
MAV_RESULT_FAILED = mav.MAV_RESULT_FAILED


@dataclass
class Identity:
    armed: bool
    mode: str
    critical: bool = False

    def base_mode(self) -> int:
        b = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.mode.startswith("AUTO") or self.mode == "OFFBOARD":
            b |= MAV_MODE_FLAG_AUTO_ENABLED | MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            b |= MAV_MODE_FLAG_SAFETY_ARMED
        return b

    def system_status(self) -> int:
        if self.critical:
            return MAV_STATE_CRITICAL
        return MAV_STATE_ACTIVE if self.armed else MAV_STATE_STANDBY


class Rate:
    """A wall-clock rate; due() says whether to send now (never bursts to catch up).

    Due times lie on the grid of multiples of the period (of the clock's zero), so streams
    whose periods divide one another fall due in the same pass and are built from the same
    snapshot (one time_boot_ms), however late a pass runs: a client can pair ATTITUDE with
    ATTITUDE_QUATERNION, as it can with PX4's."""

    def __init__(self, hz: float) -> None:
        self.set(hz)

    def set(self, hz: float) -> None:
        self.period = math.inf if hz <= 0 else 1.0 / hz
        self.next = 0.0

    def due(self, now: float) -> bool:
        if now < self.next or math.isinf(self.period):  # not yet, or off
            return False
        # the next grid point after now (1 ns of slack against float rounding at a boundary)
        self.next = (math.floor(now / self.period + 1e-9) + 1) * self.period
        return True


REPLAN_S = 1.0  # a budgeted link's rates are re-planned this often (radio timeout, signing)


class GcsEndpoint:
    """Streams, one-off messages, acks and status text on one link.

    `data_rate` (bytes/s) gives the link a stream budget: the streams start from
    budget.RADIO_HZ (PX4's radio mode) and are scaled to fit; None (UDP, TCP): the network
    rates of streams.STREAMS, with `rates` overriding some of them, never scaled."""

    def __init__(self, link: Any, heartbeat_hz: float = 1.0, rates: dict[str, float] | None = None,
                 data_rate: float | None = None):  # fmt: skip
        self.link = link
        self.mav = link.mav
        self.heartbeat_hz = heartbeat_hz
        self.heartbeat_rate = Rate(heartbeat_hz)
        self.data_rate = data_rate
        if data_rate is None:
            self.default_hz = {name: hz for name, (hz, _) in streams.STREAMS.items()}
            self.default_hz.update(rates or {})
        else:
            self.default_hz = dict(budget.RADIO_HZ)
        self.requested_hz = dict(self.default_hz)  # SET_MESSAGE_INTERVAL changes these
        self.hz = dict(self.default_hz)  # what is sent: requested, scaled to the budget
        self.rates = {name: Rate(hz) for name, hz in self.hz.items()}
        self.radio = budget.RadioThrottle()
        self.plan: budget.Plan | None = None
        self._next_plan_s = 0.0
        self._tx_room = getattr(link, "tx_room", None)  # stream links only (stream_link.py)
        self._flush = getattr(link, "flush", None)
        self.build_errors: dict[str, int] = {}
        self.replan(0.0)

    def replan(self, now_wall: float) -> None:
        """Apply the requested rates, scaled to the budget; a stream whose rate changes
        restarts on its new grid."""
        self._next_plan_s = now_wall + REPLAN_S
        if self.data_rate is None:
            hz = self.requested_hz
        else:
            self.plan = budget.plan(
                self.data_rate, self.requested_hz, self.heartbeat_hz,
                signed=bool(self.mav.signing.sign_outgoing),
                radio_mult=self.radio.factor(now_wall),
            )  # fmt: skip
            hz = self.plan.hz
        for name, h in hz.items():
            if h != self.hz.get(name):
                self.hz[name] = h
                self.rates[name].set(h)

    def radio_status(self, txbuf_pct: int, now_wall: float) -> None:
        """RADIO_STATUS from a radio on this link: its free buffer scales the streams."""
        if self.data_rate is not None:
            self.radio.update(int(txbuf_pct), now_wall)
            self.replan(now_wall)

    def can_send(self, nbytes: int) -> bool:
        """Whether `nbytes` more go out now without waiting behind the line (bulk senders,
        the parameter list, ask before each message); always on datagram links."""
        return self._tx_room is None or self._tx_room() >= nbytes

    def heartbeat(self, ident: Identity) -> None:
        mode = px4modes.lookup(ident.mode)
        self.mav.heartbeat_send(
            MAV_TYPE_QUADROTOR,
            MAV_AUTOPILOT_PX4,
            ident.base_mode(),
            mode.custom_mode,
            ident.system_status(),
        )

    def streams(
        self,
        now_wall: float,
        ident: Identity,
        snap: streams.Snapshot | Callable[[], streams.Snapshot],
    ) -> None:
        """The streams due at `now_wall`. `snap` may be a function returning the snapshot:
        it is then called only when a stream is due (most passes send nothing, and building
        a snapshot costs more than the whole pass); call it once per pass for every link
        (functools.cache) so streams of one pass share one time_boot_ms."""
        if self.data_rate is not None and now_wall >= self._next_plan_s:
            self.replan(now_wall)
        if self.heartbeat_rate.due(now_wall):
            self.heartbeat(ident)
        for name, rate in self.rates.items():
            if rate.due(now_wall):
                if callable(snap):
                    snap = snap()
                self._build(name, streams.STREAMS[name][1], snap)
        if self._flush is not None:
            self._flush()  # a stream link's queues drain at the line's pace

    def _build(self, name: str, builder, snap: streams.Snapshot) -> None:
        # A value out of its field's range (a vehicle falling for minutes, a diverged
        # estimate) must cost one message, never the autopilot.
        try:
            builder(self.mav, snap)
        except (struct.error, ValueError, OverflowError, TypeError):
            self.build_errors[name] = self.build_errors.get(name, 0) + 1

    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL: -1 off, 0 default, > 0 the interval. False: unknown."""
        name = streams.MSG_NAMES.get(msg_id)
        if name == "HEARTBEAT":
            return False  # the heartbeat rate is fixed, as in PX4
        if name not in self.rates or not math.isfinite(interval_us):
            return False
        if interval_us == -1:
            self.requested_hz[name] = 0.0
        elif interval_us == 0:
            self.requested_hz[name] = self.default_hz[name]
        elif interval_us > 0:
            self.requested_hz[name] = 1e6 / interval_us
        else:
            return False
        self.hz[name] = math.nan  # applied anew even at the same rate (PX4 restarts it)
        # no clock here: planned at the last plan's time (the radio factor's timeout is looked
        # at again at the next pass of streams())
        self.replan(self._next_plan_s - REPLAN_S)
        return True

    def request(self, msg_id: int, snap: streams.Snapshot) -> bool:
        """MAV_CMD_REQUEST_MESSAGE: send one now. False: not a message we can send."""
        name = streams.MSG_NAMES.get(msg_id)
        builder = streams.ON_REQUEST.get(name or "")
        if builder is None:
            return False
        self._build(name or "", builder, snap)
        return True

    def ack(self, msg, command: int, result: int, text: str = "") -> None:
        """COMMAND_ACK to the client that sent the command only (others did not ask)."""
        only = getattr(self.link, "only", None)
        addr = getattr(msg, "_quadsil_addr", None)
        with only(addr) if only is not None else contextlib.nullcontext():
            self.mav.command_ack_send(
                command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )

    def statustext(self, severity: int, text: str) -> None:
        self.mav.statustext_send(severity, text[:50].encode())
