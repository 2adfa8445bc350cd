"""Shared machinery of the protocol e2e tests (no tests here): the real `simplant` and
`autopilot` in lockstep, and a recording MAVLink ground station.

`Vehicle` starts both processes on free loopback ports (the autopilot's own ports too:
`--gcs-bind/--api-bind 127.0.0.1:0`), and `Station` is a pymavlink GCS whose background thread
keeps every message it receives with its wall time, so a test can ask "what arrived since
cursor c" without a `recv_match` throwing other messages away. Every wait is bounded.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from quadsil import px4modes
from tests.conftest import free_udp_port
from tests.support.params import write_params
from tests.support.procs import Proc, mavutil

# MAV_CMD
NAV_LAND, NAV_TAKEOFF, NAV_WAYPOINT = 21, 22, 16
DO_SET_MODE, DO_REPOSITION, MISSION_START = 176, 192, 300
ARM_DISARM, SET_MESSAGE_INTERVAL, REQUEST_MESSAGE = 400, 511, 512
USER_1 = 31010
# MAV_LANDED_STATE
ON_GROUND, IN_AIR, TAKEOFF, LANDING = 1, 2, 3, 4
ARMED_FLAG, CUSTOM_MODE_FLAG = 128, 1
LOITER_MODE = px4modes.lookup("AUTO.LOITER").custom_mode
ACCEPTED, TEMP_REJECTED, DENIED, UNSUPPORTED = 0, 1, 2, 3
# Station.wait gives up when simulated time stood still this long (wall seconds).
STALL_S = 10.0


class Station:
    """A ground station on udpin:127.0.0.1:PORT that records everything it hears."""

    def __init__(self, port: int, sysid: int = 255, compid: int = 190) -> None:
        self.sysid, self.compid = sysid, compid
        self.conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}",
            source_system=sysid,
            source_component=compid,
            dialect="common",
        )
        self.conn.mav.robust_parsing = True
        self.mav = self.conn.mav
        self.target = 1
        self.log: list[tuple[float, object]] = []
        # Simulated time heard (s): the sum of the forward steps of time_boot_ms (a plant
        # restart's jump back adds nothing), and when it last moved (wall clock).
        self.sim_s = 0.0
        self.sim_moved_wall = time.monotonic()
        self._last_ms: int | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._rx, daemon=True)
        self._t.start()

    def _rx(self) -> None:
        while not self._stop.is_set():
            try:
                m = self.conn.recv_match(blocking=True, timeout=0.1)
            except (OSError, ValueError):
                continue
            if m is None or m.get_type() == "BAD_DATA":
                continue
            now = time.monotonic()
            ms = getattr(m, "time_boot_ms", None)
            with self._lock:
                if ms is not None:
                    if self._last_ms is not None and ms > self._last_ms:
                        self.sim_s += (ms - self._last_ms) * 1e-3
                        self.sim_moved_wall = now
                    self._last_ms = ms
                self.log.append((now, m))

    def close(self) -> None:
        self._stop.set()
        self._t.join(2)
        self.conn.close()

    # --- what arrived ---------------------------------------------------------------------
    def cursor(self) -> int:
        with self._lock:
            return len(self.log)

    def since(self, cursor: int, kind: str | tuple[str, ...] | None = None) -> list:
        kinds = (kind,) if isinstance(kind, str) else kind
        with self._lock:
            got = self.log[cursor:]
        return [m for _, m in got if kinds is None or m.get_type() in kinds]

    def timed(self, cursor: int, kind: str) -> list[tuple[float, object]]:
        with self._lock:
            got = self.log[cursor:]
        return [(t, m) for t, m in got if m.get_type() == kind]

    def wait(
        self,
        kind: str | tuple[str, ...],
        pred: Callable[[object], bool] = lambda m: True,
        timeout: float = 10.0,
        cursor: int | None = None,
    ):
        """The first `kind` message after `cursor` (default: now) satisfying `pred`, within
        `timeout` (see `until`)."""
        kinds = (kind,) if isinstance(kind, str) else kind
        seen = self.cursor() if cursor is None else cursor

        def found():
            nonlocal seen
            with self._lock:
                new = self.log[seen:]
            seen += len(new)
            return next((m for _, m in new if m.get_type() in kinds and pred(m)), None)

        return self.until(found, timeout, f"{kind} matching")

    def until(self, cond: Callable[[], object], timeout: float, what: str, poll: float = 0.01):
        """cond()'s first true value. `timeout` is in seconds of wall time *and* of simulated
        time: it runs out when both have passed (a loaded machine slows the lockstep
        simulation, a fast one outruns the wall clock; neither is the vehicle's fault), or
        when the simulation stood still for STALL_S of wall time (a dead plant or autopilot).
        Always bounded: the per-test timeout (pyproject.toml) is the last word."""
        end = time.monotonic() + timeout
        sim_end = self.sim_s + timeout
        while True:
            v = cond()
            if v:
                return v
            now = time.monotonic()
            if now >= end and (self.sim_s >= sim_end or now - self.sim_moved_wall > STALL_S):
                raise TimeoutError(f"no {what} within {timeout:g} s (wall and simulated)")
            time.sleep(poll)

    def latest(self, kind: str, timeout: float = 5.0):
        return self.wait(kind, timeout=timeout)

    def texts(self, cursor: int) -> list[str]:
        return [m.text for m in self.since(cursor, "STATUSTEXT")]

    def wait_text(self, fragment: str, cursor: int, timeout: float = 10.0) -> str:
        m = self.wait("STATUSTEXT", lambda m: fragment.lower() in m.text.lower(), timeout, cursor)
        return m.text

    # --- talking --------------------------------------------------------------------------
    def wait_heartbeat(self, timeout: float = 30.0):
        m = self.wait("HEARTBEAT", lambda m: m.autopilot != 8, timeout, cursor=0)
        self.target = m.get_srcSystem()
        self.mav.heartbeat_send(6, 8, 0, 0, 4)  # a GCS, so the autopilot sees us
        return m

    def command_long(self, cmd: int, *params: float, confirmation: int = 0) -> None:
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        self.mav.command_long_send(self.target, 1, cmd, confirmation, *p)

    def command(self, cmd: int, *params: float, timeout: float = 5.0, confirmation: int = 0):
        """COMMAND_LONG and its COMMAND_ACK."""
        c = self.cursor()
        self.command_long(cmd, *params, confirmation=confirmation)
        return self.wait("COMMAND_ACK", lambda m: m.command == cmd, timeout, c)

    def command_int(
        self, cmd: int, p1=0.0, p2=0.0, p3=0.0, p4=0.0, x=0, y=0, z=0.0, frame=0, timeout=5.0
    ):
        c = self.cursor()
        self.mav.command_int_send(self.target, 1, frame, cmd, 0, 0, p1, p2, p3, p4, x, y, z)
        return self.wait("COMMAND_ACK", lambda m: m.command == cmd, timeout, c)

    def set_mode(self, main: int, sub: int = 0):
        return self.command(DO_SET_MODE, CUSTOM_MODE_FLAG, main, sub)

    def heartbeat_now(self, timeout: float = 3.0):
        return self.wait("HEARTBEAT", lambda m: m.autopilot != 8, timeout)

    def arm_when_ready(self, timeout: float = 40.0) -> None:
        """Arming waits for the estimator to converge (pre-arm check), as PX4's does."""

        def try_arm() -> bool:
            return self.command(ARM_DISARM, 1).result == ACCEPTED

        self.until(try_arm, timeout, "arming accepted", poll=0.3)

    def param_set(self, name: str, value: float, timeout: float = 5.0):
        c = self.cursor()
        self.mav.param_set_send(self.target, 1, name.encode(), value, 9)  # MAV_PARAM_TYPE_REAL32
        return self.wait("PARAM_VALUE", lambda m: m.param_id == name, timeout, c)

    def param_read(self, name: str, timeout: float = 5.0):
        c = self.cursor()
        self.mav.param_request_read_send(self.target, 1, name.encode(), -1)
        return self.wait("PARAM_VALUE", lambda m: m.param_id == name, timeout, c)


class Setpoints:
    """SET_POSITION_TARGET_LOCAL_NED position setpoints streamed at `hz` from a thread."""

    # use x, y, z; ignore velocity, acceleration, yaw, yaw rate (bit 9, FORCE_SET, clear)
    POSITION_ONLY = 0b1101_1111_1000

    def __init__(self, st: Station, hz: float = 10.0) -> None:
        self.st, self.period = st, 1.0 / hz
        self.target: tuple[float, float, float] | None = None
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            if self.target is not None:
                n, e, d = self.target
                self.st.mav.set_position_target_local_ned_send(
                    0, self.st.target, 1, 1, self.POSITION_ONLY, n, e, d, 0, 0, 0, 0, 0, 0, 0, 0
                )
            time.sleep(self.period)

    def stop(self) -> None:
        self._stop.set()
        self._t.join(2)


class Vehicle:
    """simplant (hover scenario) + autopilot in lockstep, with a Station on the GCS link."""

    def __init__(self, tmp_path: Path, sections: dict | None = None, api_port: int | None = None,
                 ap_args: tuple[str, ...] = ()):  # fmt: skip
        self.plant_port, self.gcs_port = free_udp_port(), free_udp_port()
        self.plant = Proc(
            ["simplant", "--link", f"udpin:127.0.0.1:{self.plant_port}", "--scenario", "hover",
             "--seed", "3"],
            "simplant",
        )  # fmt: skip
        api = ["--api", "none"]
        if api_port is not None:
            api = ["--api", f"udpout:127.0.0.1:{api_port}", "--api-bind", "127.0.0.1:0"]
        self.ap = Proc(
            ["autopilot", "--plant", f"udpout:127.0.0.1:{self.plant_port}",
             "--gcs", f"udpout:127.0.0.1:{self.gcs_port}", "--gcs-bind", "127.0.0.1:0",
             *api, "--no-zenoh", "--params", write_params(tmp_path, sections), *ap_args],
            "autopilot",
        )  # fmt: skip
        self.st = Station(self.gcs_port)

    def stop(self) -> None:
        self.st.close()
        self.ap.stop()
        self.plant.stop()

    def output(self) -> str:
        return self.ap.output + "\n" + self.plant.output


@contextlib.contextmanager
def vehicle(tmp_path: Path, sections: dict | None = None, api_port: int | None = None,
            ap_args: tuple[str, ...] = ()):  # fmt: skip
    v = Vehicle(tmp_path, sections, api_port, ap_args)
    try:
        try:
            v.st.wait_heartbeat(30)
        except TimeoutError as e:
            raise TimeoutError(f"{e}\n{v.output()}") from None
        yield v
    finally:
        v.stop()


@contextlib.contextmanager
def bounded(seconds: float) -> Iterator[None]:
    """Fail with a clear message when a block takes longer than it should (wall time)."""
    t0 = time.monotonic()
    yield
    took = time.monotonic() - t0
    assert took < seconds, f"took {took:.1f} s > {seconds:g} s"


def takeoff(st: Station, alt_above_home_m: float = 2.0, timeout: float = 40.0):
    """Arm, take off to alt_above_home_m (AMSL from HOME_POSITION), wait until in air at it."""
    st.arm_when_ready()
    st.command(REQUEST_MESSAGE, 242)
    home = st.latest("HOME_POSITION")
    ack = st.command(NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                     home.altitude / 1000.0 + alt_above_home_m)  # fmt: skip
    assert ack.result == ACCEPTED, ack
    z = home.z - alt_above_home_m
    st.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == IN_AIR, timeout)
    # The climb is over when the reference rests at the altitude, and the vehicle is there.
    st.wait("POSITION_TARGET_LOCAL_NED", lambda m: abs(m.z - z) < 1e-3 and abs(m.vz) < 1e-3,
            timeout)  # fmt: skip
    st.wait("LOCAL_POSITION_NED", lambda m: abs(m.z - z) < 0.1, timeout)
    # ... and the mode says so (AUTO.TAKEOFF -> AUTO.LOITER), as a test's "before" must see.
    st.wait("HEARTBEAT", lambda m: m.custom_mode == LOITER_MODE, timeout)
    return home


def quat_to_euler(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """Hamilton (w, x, y, z) -> ZYX Euler (roll, pitch, yaw), rad; written here, independently
    of quadsil.frames, so the check is not the code checking itself."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def angle_diff(a: float, b: float) -> float:
    return (a - b + math.pi) % (2 * math.pi) - math.pi
