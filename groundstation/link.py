"""The MAVLink client: connect, find the vehicle, send commands and wait for their ACKs.

One `VehicleLink` wraps one pymavlink connection. Every wait has a deadline; every received
message goes through `recv()`, which keeps the latest message of each type (`last`), collects
STATUSTEXT, feeds the listeners (the tlog recorder) and sends our own GCS HEARTBEAT at 1 Hz so
the vehicle keeps us as a client (PX4 and QGroundControl do the same).

TCP (`--link tcp:127.0.0.1:5760`, ArduPilot SITL's default): gs is the client; nothing
listening there is an error at once (exit 1), not a timeout.

Several `gs` at once (docs/groundstation.md): the default link `udpin:127.0.0.1:14550` listens
where the autopilot sends, as QGroundControl does. Only one process can own that port; a
second `gs` finds it taken and falls back to `udpout:127.0.0.1:18570+i` (PX4 SITL's local GCS
port of instance i = sysid - 1), sending a HEARTBEAT first so the autopilot learns its address
and answers it there.

Over 400 lines: the link (connect, identify the vehicle, wait for ACKs with timeouts) and
the URL checks are one contract that every command depends on.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

import contextlib
import math
import socket
import struct
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from pymavlink import mavutil

from quadsil import mav, wire
from quadsil.linkurl import mavutil_target

GCS_LISTEN_DEFAULT = f"udpin:127.0.0.1:{wire.GCS_PORT}"
VEHICLE_GCS_PORT = wire.GCS_BIND_PORT  # PX4 SITL: instance i answers ground stations on 18570 + i

# MAVLink identifiers used here (common.xml)
MAV_TYPE_GCS = mav.MAV_TYPE_GCS
MAV_AUTOPILOT_INVALID = mav.MAV_AUTOPILOT_INVALID
MAV_STATE_ACTIVE = mav.MAV_STATE_ACTIVE
MAV_COMP_ID_MISSIONPLANNER = mav.MAV_COMP_ID_MISSIONPLANNER
MAV_COMP_ID_AUTOPILOT1 = mav.MAV_COMP_ID_AUTOPILOT1

MAV_RESULT = {
    0: "ACCEPTED",
    1: "TEMPORARILY_REJECTED",
    2: "DENIED",
    3: "UNSUPPORTED",
    4: "FAILED",
    5: "IN_PROGRESS",
    6: "CANCELLED",
    7: "COMMAND_LONG_ONLY",
    8: "COMMAND_INT_ONLY",
    9: "UNSUPPORTED_MAV_FRAME",
}
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_IN_PROGRESS = 5

ACK_TIMEOUT_S = 1.0  # per attempt (MAVSDK uses 0.5 s, QGroundControl ~1.2 s)
COMMAND_RETRIES = 3  # re-sends after the first attempt


class GsError(Exception):
    """A failure the CLI reports as one clear line; `code` is the exit status."""

    code = 1


class NoVehicle(GsError):
    pass


class Rejected(GsError):
    pass


class UsageError(GsError):
    code = 2


@dataclass
class CommandResult:
    command: int
    result: int
    attempts: int
    texts: list[str] = field(default_factory=list)  # STATUSTEXT seen while waiting

    @property
    def ok(self) -> bool:
        return self.result == MAV_RESULT_ACCEPTED

    @property
    def result_name(self) -> str:
        return MAV_RESULT.get(self.result, str(self.result))

    def describe(self) -> str:
        why = f": {'; '.join(self.texts)}" if self.texts else ""
        return f"{self.result_name}{why}"


def port_in_use(host: str, port: int) -> bool:
    """True if a UDP socket already holds host:port. pymavlink binds with SO_REUSEADDR, under
    which Linux would let a second listener share the port (and split the traffic), so probe
    with a plain bind."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind((host, port))
    except OSError:
        return True
    finally:
        s.close()
    return False


def fallback_url(sysid: int) -> str:
    return f"udpout:127.0.0.1:{VEHICLE_GCS_PORT + max(0, sysid - 1)}"


NETWORK_LINKS = ("udpin", "udpout", "udp", "udpbcast", "tcp", "tcpin")
LINK_FORMS = (
    "udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, serial:/dev/ttyX:BAUD "
    "or a serial device"
)


def check_url(url: str) -> None:
    """UsageError (exit 2) for a link URL pymavlink would trip over with a traceback or an
    unrelated message: an unknown scheme, a missing host or a port outside 1..65535. Serial
    devices (/dev/..., COMn, with an optional ',BAUD') pass through unchecked."""
    if url.startswith("/dev/") or url.upper().startswith("COM"):
        return
    if url.startswith("serial:"):  # quadsil's spelling (quadsil/linkurl.py), as every program's
        try:
            mavutil_target(url)
        except ValueError as e:
            raise UsageError(f"bad link: {e}") from None
        return
    kind, _, rest = url.partition(":")
    if kind not in NETWORK_LINKS:
        raise UsageError(f"bad link {url!r}: expected {LINK_FORMS}")
    host, _, port_s = rest.rpartition(":")
    if not host or not port_s.isdigit() or not 1 <= int(port_s) <= 65535:
        raise UsageError(f"bad link {url!r}: expected {kind}:HOST:PORT with a port in 1..65535")


def resolve_url(url: str, sysid: int, fallback: bool = True) -> tuple[str, str | None]:
    """(the URL to open, a note for stderr or None). A taken `udpin` port falls back to the
    vehicle's own GCS port when `fallback` is set; otherwise that is an error. A malformed
    URL is a UsageError (check_url)."""
    check_url(url)
    kind, _, rest = url.partition(":")
    if kind in ("udpin", "udp") and ":" in rest:
        host, _, port_s = rest.rpartition(":")
        try:
            port = int(port_s)
        except ValueError:
            raise UsageError(f"bad link {url!r}: port must be a number") from None
        if port_in_use(host or "0.0.0.0", port):
            if not fallback:
                raise GsError(f"{url}: port {port} is taken by another program")
            alt = fallback_url(sysid)
            return alt, f"gs: {host}:{port} is taken (another gs?); talking to the vehicle on {alt}"
    return url, None


def _is_tcp(url: str) -> bool:
    return url.partition(":")[0] == "tcp"


def _tcp_options(url: str) -> dict:
    """A TCP client (ArduPilot SITL listens on 5760): one connect attempt, no silent
    reconnects, so a peer that is not there is an error at once instead of a retry loop."""
    return {"retries": 0} if _is_tcp(url) else {}


class VehicleLink:
    """A ground station's connection to one vehicle (the first autopilot heard, or `sysid`)."""

    def __init__(
        self,
        url: str = GCS_LISTEN_DEFAULT,
        sysid: int | None = None,
        timeout_s: float = 10.0,
        source_system: int = 255,
        source_component: int = MAV_COMP_ID_MISSIONPLANNER,
        fallback: bool = True,
        quiet: bool = False,
        signing_key: str | None = None,
    ) -> None:
        self.requested_url = url
        self.url, note = resolve_url(url, sysid or 1, fallback)
        if note and not quiet:
            print(note, file=sys.stderr)
        self.fell_back = note is not None
        self.timeout_s = timeout_s
        self.target_system = sysid or 0
        self.target_component = MAV_COMP_ID_AUTOPILOT1
        device, serial_kw = mavutil_target(self.url)  # serial:/dev/ttyX:BAUD -> device, baud
        try:
            self.conn = mavutil.mavlink_connection(
                device,
                source_system=source_system,
                source_component=source_component,
                dialect="common",
                **_tcp_options(self.url),
                **serial_kw,
            )
        except (OSError, ValueError) as e:
            why = getattr(e, "strerror", None) or e
            hint = " (nothing listens there: is the vehicle running?)" if _is_tcp(url) else ""
            raise GsError(f"cannot open link {self.url}: {why}{hint}") from None
        self.conn.mav.robust_parsing = True
        self.mav = self.conn.mav
        if signing_key is not None:
            from quadsil import signing

            try:
                signing.apply(self.mav, signing.load_key(signing_key))
            except signing.SigningKeyError as e:
                self.conn.close()
                raise UsageError(str(e)) from None
        self.last: dict[str, object] = {}
        self.last_wall: dict[str, float] = {}
        self.texts: list[tuple[float, int, str]] = []  # (wall time, severity, text)
        self.listeners: list[Callable[[object], None]] = []
        self.param_types: dict[str, int] = {}  # name -> MAV_PARAM_TYPE, from PARAM_VALUE
        self.param_bytewise = True  # PX4's integer encoding; the dialect decides on connect
        self._connected = False  # the dialect's on_connect has run
        self.streamer = None  # a trajectory streamed from gs (groundstation.trajstream)
        self.takeoff_alt_m: float | None = None  # the last takeoff's target above home
        self.last_tracking: dict | None = None  # the last streamed trajectory's errors
        self.other_sysids: set[int] = set()  # vehicles heard that are not target_system
        self.received = 0
        self.bad = 0
        self._next_hb = 0.0
        self._periodic: list[list] = []  # [period_s, fn, next_due]: run from recv()
        self.heartbeat()  # udpout: the vehicle learns our address from it

    # --- periodic senders (the offboard stream) -----------------------------------------
    def add_periodic(self, period_s: float, fn: Callable[[], None]) -> list:
        """Call fn every period_s while anyone waits in recv() (all waits do)."""
        job = [period_s, fn, time.monotonic()]
        self._periodic.append(job)
        return job

    def remove_periodic(self, job: list) -> None:
        if job in self._periodic:
            self._periodic.remove(job)

    # --- receiving ---------------------------------------------------------------------
    def heartbeat(self) -> None:
        self.mav.heartbeat_send(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE)
        self._next_hb = time.monotonic() + 1.0

    def _accept(self, msg) -> bool:
        if msg.get_type() == "BAD_DATA":
            self.bad += 1
            return False
        src = msg.get_srcSystem()
        if self.target_system and src != self.target_system:
            if msg.get_type() == "HEARTBEAT" and msg.type != MAV_TYPE_GCS:
                self.other_sysids.add(src)
            return False
        if msg.get_type() == "HEARTBEAT":
            if msg.autopilot == MAV_AUTOPILOT_INVALID or msg.type == MAV_TYPE_GCS:
                return False  # another ground station, not a vehicle
            if not self.target_system:
                self.target_system = src
                self.target_component = msg.get_srcComponent()
        return True

    def recv(self, types: Iterable[str] | str | None = None, timeout_s: float = 0.0):
        """The next accepted message of one of `types` (any if None) within timeout_s, or None.
        Every message read on the way updates the cache and the listeners."""
        if isinstance(types, str):
            types = (types,)
        wanted = None if types is None else set(types)
        end = time.monotonic() + max(0.0, timeout_s)
        while True:
            now = time.monotonic()
            if now >= self._next_hb:
                self.heartbeat()
            for job in self._periodic:
                if now >= job[2]:
                    job[2] = max(job[2] + job[0], now)
                    job[1]()
            try:
                msg = self.conn.recv_msg()
            except (OSError, ValueError, IndexError, TypeError, KeyError, struct.error):
                self.bad += 1
                msg = None
            if msg is not None:
                if not self._accept(msg):
                    continue
                self.received += 1
                kind = msg.get_type()
                self.last[kind] = msg
                self.last_wall[kind] = now
                if kind == "STATUSTEXT":
                    self.texts.append((now, msg.severity, _text(msg)))
                for fn in self.listeners:
                    fn(msg)
                if wanted is None or kind in wanted:
                    return msg
                continue
            if now >= end:
                return None
            wait = min(0.05, end - now)
            if self._periodic:
                wait = min(wait, max(0.0, min(j[2] for j in self._periodic) - now))
            self.conn.select(wait)

    def drain(self, duration_s: float = 0.0) -> None:
        """Read (and cache) everything for duration_s."""
        end = time.monotonic() + duration_s
        while self.recv(None, max(0.0, end - time.monotonic())) is not None:
            if time.monotonic() >= end:
                break

    def wait_heartbeat(self, timeout_s: float | None = None):
        t = self.timeout_s if timeout_s is None else timeout_s
        m = self.recv("HEARTBEAT", t)
        if m is None:
            if self.other_sysids:
                heard = ", ".join(str(x) for x in sorted(self.other_sysids))
                raise NoVehicle(
                    f"no heartbeat from system {self.target_system} on {self.url} within "
                    f"{t:g} s, but heard system(s) {heard} (--sysid; PX4 SITL instance i is "
                    "i + 1)"
                )
            raise NoVehicle(
                f"no vehicle heartbeat on {self.url} within {t:g} s "
                "(is the autopilot running? try `gs sitl`, or --link)"
            )
        if not self._connected:
            from groundstation import dialects  # it imports this module

            self._connected = True
            dialects.on_connect(self, m)
        return m

    def wait_for(
        self, pred: Callable[[object], bool], types: Iterable[str] | str, timeout_s: float
    ):
        """The first message of `types` for which pred(msg) holds, or None at the deadline."""
        end = time.monotonic() + timeout_s
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return None
            m = self.recv(types, left)
            if m is not None and pred(m):
                return m

    # --- commands ----------------------------------------------------------------------
    def _texts_since(self, t0: float) -> list[str]:
        return [t for w, _, t in self.texts if w >= t0]

    def command_long(
        self,
        command: int,
        params: Iterable[float] = (),
        ack_timeout_s: float = ACK_TIMEOUT_S,
        retries: int = COMMAND_RETRIES,
    ) -> CommandResult:
        """COMMAND_LONG per the MAVLink command protocol: wait for its COMMAND_ACK, re-send
        with confirmation + 1 when none comes, keep waiting (no re-send) on IN_PROGRESS.
        Raises NoVehicle when nothing answers."""
        p = [float(v) for v in params] + [0.0] * 7
        p = p[:7]

        def send(attempt: int) -> None:
            self.mav.command_long_send(
                self.target_system, self.target_component, command, attempt, *p
            )

        return self._command(command, send, ack_timeout_s, retries)

    def command_int(
        self,
        command: int,
        frame: int,
        params: Iterable[float] = (),
        x: int = 0,
        y: int = 0,
        z: float = 0.0,
        ack_timeout_s: float = ACK_TIMEOUT_S,
        retries: int = COMMAND_RETRIES,
    ) -> CommandResult:
        """COMMAND_INT (no confirmation field: a re-send is identical), same waiting rules."""
        p = [float(v) for v in params] + [0.0] * 4
        p = p[:4]

        def send(_attempt: int) -> None:
            self.mav.command_int_send(
                self.target_system, self.target_component, frame, command, 0, 0, *p, x, y, z
            )

        return self._command(command, send, ack_timeout_s, retries)

    def _command(
        self, command: int, send: Callable[[int], None], ack_timeout_s: float, retries: int
    ) -> CommandResult:
        t0 = time.monotonic()
        overall = t0 + max(self.timeout_s, ack_timeout_s)
        attempt = 0
        while attempt <= retries and time.monotonic() < overall:
            send(attempt)
            attempt += 1
            end = min(overall, time.monotonic() + ack_timeout_s)
            while True:
                left = end - time.monotonic()
                if left <= 0:
                    break
                m = self.recv("COMMAND_ACK", left)
                if m is None or m.command != command:
                    continue
                if m.result == MAV_RESULT_IN_PROGRESS:
                    end = overall  # the vehicle is working on it: wait, do not re-send
                    continue
                self.drain(0.05)  # the STATUSTEXT explaining a rejection follows the ACK
                return CommandResult(command, m.result, attempt, self._texts_since(t0))
        raise NoVehicle(
            f"no COMMAND_ACK for command {command} after {attempt} attempt(s) "
            f"in {time.monotonic() - t0:.1f} s on {self.url}"
        )

    def require(self, res: CommandResult, what: str) -> CommandResult:
        if not res.ok:
            raise Rejected(f"{what} rejected: {res.describe()}")
        return res

    def request_message(self, msg_id: int, kind: str, timeout_s: float = 3.0):
        """MAV_CMD_REQUEST_MESSAGE (512) and wait for the message; None if it never comes."""
        t0 = time.monotonic()
        res = self.command_long(512, [msg_id], retries=1)
        if not res.ok:
            return None
        m = self.last.get(kind)
        if m is not None and self.last_wall.get(kind, 0.0) >= t0:
            return m
        return self.recv(kind, timeout_s)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.conn.close()


def _text(msg) -> str:
    t = msg.text
    if isinstance(t, bytes):
        t = t.decode(errors="replace")
    return t.rstrip("\x00")


def finite_or_nan(v: float | None) -> float:
    return math.nan if v is None or not math.isfinite(v) else float(v)
