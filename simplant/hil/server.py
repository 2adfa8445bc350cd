"""The plant's side of the HIL link: configuration, lifecycle and one exchange step's I/O.

`HilServer` owns the transport, the encoder, the parser, the counters and the CSV log; the
stepping policy lives in `simplant.hil.lockstep` (default) and `simplant.hil.realtime`.

Over 400 lines: the server's state (plant, transport, encoder, counters, log) is shared by
the lockstep and real-time drivers (lockstep.py, realtime.py), which stay apart.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

import contextlib
import math
import select
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from quadsil import frames, signing, wire
from quadsil.gcpolicy import LoopGc
from simplant.hil.actuators import ActuatorInterpreter, Actuators, Inputs
from simplant.hil.encoding import Encoder
from simplant.hil.full_scale import check_full_scale
from simplant.hil.lockstep import run_lockstep
from simplant.hil.parsing import MSG_ACTUATORS, DatagramParser
from simplant.hil.realtime import run_realtime
from simplant.hil.stats import HilCounters
from simplant.hil.transports import Transport, open_transport
from simplant.pacing import Pacer


class PlantLike(Protocol):
    """What the server needs from `simplant.plant.Plant` (duck-typed, so tests can stand in)."""

    def step(self, u_cmd: Sequence[float], dt_s: float) -> Any: ...

    def sample_sensors(self) -> Any: ...


@dataclass(frozen=True, slots=True)
class HilConfig:
    """How the link runs (the CLI's options)."""

    link: str = wire.DEFAULT_PLANT_LISTEN
    realtime: bool = False
    rate_hz: float = 500.0  # exchange steps per simulated second
    lockstep_timeout_s: float = 0.5  # wall time before step k is re-sent
    stale_controls_s: float = 0.5  # real time: older controls (or none) = zero inputs
    duration_s: float | None = None  # simulated seconds; None = until stopped
    log_path: str | None = None  # CSV of every step
    # Lockstep: poll the socket (no sleep) for up to this long after each send before
    # blocking in select(). Saves the wake-up (~30-40 us) on each exchange when each process
    # has a core of its own; burns that core otherwise. 0 = off (the default).
    spin_s: float = 0.0
    # PX4's boot: until the peer's first answer, send a step every period of wall time and
    # take it with zero inputs (PX4 answers nothing while it boots; re-sending one step would
    # deadlock it). Again after each new stream client. Off: strict lockstep from step 0.
    freerun_until_answer: bool = False
    time_origin_us: int = 0  # time_usec of step 0 (PX4 reads 0 as "unset": use > 0 for it)
    actuators: str | None = None  # "wrench" or "quad_x"; None: the vehicle file's
    # Lockstep pacing (simplant.pacing): simulated time held to this x wall time; inf = as
    # fast as the peer answers (the API's default; the CLI's is 1, PX4_SIM_SPEED_FACTOR's).
    speed_factor: float = math.inf

    def validate(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0.0):
            raise ValueError(f"rate must be > 0 Hz, got {self.rate_hz}")
        if not (self.lockstep_timeout_s > 0.0):
            raise ValueError(f"lockstep timeout must be > 0 s, got {self.lockstep_timeout_s}")
        if self.duration_s is not None and not (self.duration_s >= 0.0):
            raise ValueError(f"duration must be >= 0 s, got {self.duration_s}")
        if not (0.0 <= self.spin_s <= wire.SPIN_MAX_US * 1e-6):
            raise ValueError(
                f"spin must be in [0, {wire.SPIN_MAX_US * 1e-6:g}] s, got {self.spin_s}"
            )
        if not 0 <= self.time_origin_us < 2**62:
            raise ValueError(f"time origin must be >= 0 us, got {self.time_origin_us}")
        if not (self.speed_factor > 0.0):  # NaN fails too; inf is "max"
            raise ValueError(f"speed factor must be > 0 (inf: max), got {self.speed_factor}")
        if self.actuators not in (None, "wrench", "quad_x"):
            raise ValueError(f"actuators must be wrench or quad_x, got {self.actuators!r}")


LOG_FLUSH_S = 0.5  # the CSV log reaches the disk at least this often (wall seconds)
LOG_COLUMNS = (
    "t_s",
    "x_m",
    "y_m",
    "z_m",
    "vx_mps",
    "vy_mps",
    "vz_mps",
    "phi_rad",
    "theta_rad",
    "psi_rad",
    "p_radps",
    "q_radps",
    "r_radps",
    "u1_cmd",
    "u2_cmd",
    "u3_cmd",
    "u4_cmd",
    "u1_app",
    "u2_app",
    "u3_app",
    "u4_app",
    "armed",
)


class HilServer:
    """The plant's side of the HIL link, usable in-process (tests) and by `simplant`.

        server = HilServer(plant, HilConfig(link="udpin:127.0.0.1:4560"))
        server.open()            # bind; server.local_address tells where
        counters = server.run()  # blocks: until duration, stop() or a signal via stop()
        server.close()

    `stop()` may be called from another thread or a signal handler. The plant is duck-typed
    (`step(u, dt_s) -> PlantState`, `sample_sensors() -> SensorFrame`, `state`, `scenario`,
    `vehicle`); see `simplant.plant`.
    """

    def __init__(
        self,
        plant: PlantLike,
        config: HilConfig | None = None,
        *,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.plant = plant
        self.config = config or HilConfig()
        self.config.validate()
        self.counters = HilCounters()
        self.encoder = Encoder()
        self.parser = DatagramParser()
        self.clock = clock
        self.pacer = Pacer(self.config.speed_factor, clock=clock)
        # The collector runs after each send, on schedule, not inside a step (quadsil.gcpolicy).
        self.gc = LoopGc()
        self.home = _plant_home(plant)
        self.gravity_mps2 = _plant_gravity(plant)
        self.dt_s = 1.0 / self.config.rate_hz
        p_us = 1e6 / self.config.rate_hz
        self._period_us_int = int(p_us) if p_us == int(p_us) else 0
        self.transport: Transport | None = None
        vehicle = getattr(plant, "vehicle", None)
        mode = self.config.actuators or getattr(
            getattr(vehicle, "actuators", None), "mode", "wrench"
        )
        self.actuators = ActuatorInterpreter(mode, vehicle)
        self._vehicle = vehicle if mode == "wrench" else None  # quad_x: motors, not limits
        self._stop = False
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._reset_pending = True
        self._log = None
        self._log_flushed = 0.0
        self._log_dirty = False
        self.k = 0  # index of the next exchange step
        self.state = _plant_state(plant)
        self.last_actuators: Actuators | None = None
        self._spin_s = 0.0 if self.config.realtime else self.config.spin_s
        self._spin_until = 0.0

    # --- lifecycle ---------------------------------------------------------------------
    def enable_signing(self, key: bytes, link_id: int = 0) -> None:
        """MAVLink 2 signing on the plant link: every frame out signed, every frame in must be
        signed with the same key (no unsigned exceptions: both ends are machines), replays
        refused. Frames then go through pymavlink (quadsil.hilcodec takes unsigned ones only).
        """
        signing.apply(self.encoder.mav, key, link_id, unsigned_ok=frozenset())
        signing.apply(self.parser.mav, key, link_id, unsigned_ok=frozenset())

    def open(self) -> HilServer:
        if self.transport is None:
            self.transport = open_transport(self.config.link)
            self.parser.stream = self.transport.stream
        if self.config.log_path and self._log is None:
            self._log = open(self.config.log_path, "w", buffering=1 << 16)  # noqa: SIM115
            self._log.write(",".join(LOG_COLUMNS) + "\n")
            self._log.flush()
        return self

    @property
    def local_address(self) -> Any:
        assert self.transport is not None, "open() first"
        return self.transport.local_address

    def stop(self) -> None:
        """Ask run() to return soon (thread- and signal-safe)."""
        self._stop = True
        with contextlib.suppress(OSError):
            os.write(self._wake_w, b"x")

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()
            self.transport = None
        if self._log is not None:
            self._log.close()
            self._log = None
        for fd in (self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)
        self._wake_r = self._wake_w = -1

    def reset(self) -> None:
        """Restart the simulation at t = 0 (plant.reset()); the next HIL_SENSOR carries the
        reset bit and ODOMETRY.reset_counter goes up. Call between runs, not during run()."""
        self.plant.reset()
        self.state = _plant_state(self.plant)
        self.k = 0
        self.actuators.reset()
        self._reset_pending = True
        self.encoder.reset_counter += 1
        self._stop = False
        with contextlib.suppress(OSError):
            while os.read(self._wake_r, 4096):
                pass

    def __enter__(self) -> HilServer:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def run(self) -> HilCounters:
        """Wait for the peer, then exchange steps until the duration or stop()."""
        self.open()
        self.gc.start()  # everything is built: freeze it, before anyone waits on us
        if self.transport.listen and self.transport.peer is None and not self._wait_for_peer():
            self.gc.stop()
            return self.counters
        t0 = time.monotonic()  # the peer is here: what follows is the stepping itself
        try:
            if self.config.realtime:
                run_realtime(self)
            else:
                run_lockstep(self)
        finally:
            self.counters.stepping_wall_s = time.monotonic() - t0
            self.counters.paced_sleep_s = self.pacer.slept_s
            self.gc.stop()
            self.counters.gc = self.gc.report()
            if self._log is not None:
                self._log.flush()
        return self.counters

    # --- helpers -----------------------------------------------------------------------
    def time_usec(self, k: int) -> int:
        """Wire time of exchange step k, us: `time_origin_us` (default 0) + k periods."""
        if self._period_us_int:
            return self.config.time_origin_us + k * self._period_us_int
        return self.config.time_origin_us + round(k * 1e6 / self.config.rate_hz)

    def _steps_limit(self) -> int | None:
        d = self.config.duration_s
        return None if d is None else round(d * self.config.rate_hz)

    def _wait(self, timeout_s: float) -> bool:
        """Block until a datagram or a wake-up, at most timeout_s. True if readable."""
        tr = self.transport
        if self._log_dirty:  # wake up in time to flush: the CSV is on disk within ~0.5 s
            now = self.clock()
            if now - self._log_flushed >= LOG_FLUSH_S:
                self._log.flush()
                self._log_flushed, self._log_dirty = now, False
            else:
                timeout_s = min(timeout_s, self._log_flushed + LOG_FLUSH_S - now)
        if tr.fd is None:  # a transport without a pollable fd: poll it
            time.sleep(min(timeout_s, 0.001))
            return True
        fds = [tr.fd, self._wake_r]
        if getattr(tr, "pending", False):  # a TCP client's backlog: flush as it drains
            with contextlib.suppress(OSError, ValueError):
                if select.select([], [tr.fd], [], 0.0)[1]:
                    tr.flush()
            timeout_s = min(timeout_s, 0.001)
        try:
            if self._spin_until:  # lockstep spin window: poll without sleeping
                t_spin = time.perf_counter()
                spin_end = min(self._spin_until, t_spin + timeout_s)
                while time.perf_counter() < spin_end:
                    if select.select(fds, [], [], 0.0)[0]:
                        return True
                self._spin_until = 0.0
                timeout_s -= time.perf_counter() - t_spin
            r, _, _ = select.select(fds, [], [], max(0.0, timeout_s))
        except (OSError, ValueError):
            return False
        return bool(r)

    def _wait_for_peer(self) -> bool:
        """Until the first valid MAVLink frame arrives (the autopilot speaks first), or a
        stream client connects (PX4 speaks first too, but need not)."""
        tr = self.transport
        while not self._stop:
            if not self._wait(1.0):
                continue
            while not self._stop:
                data = tr.recv()
                if data is None:
                    if tr.stream and tr.peer is not None:
                        self.parser.reset()
                        return True
                    break
                if self._handle_datagram(data, None) is not None or self.transport.peer:
                    return True
        return False

    def _handle_datagram(self, data: bytes, want_usec: int | None) -> Actuators | None:
        """Parse one datagram, update counters; the controls for `want_usec` if present
        (want_usec None: the newest controls in it, for real time and the first contact)."""
        c = self.counters
        before = self.parser.malformed
        msgs = self.parser.parse(data)
        c.malformed += self.parser.malformed - before
        if not msgs:
            return None
        use, changed = self.transport.accept_peer(self.config.lockstep_timeout_s)
        if changed:
            c.peer_changes += 1
        if not use:
            c.foreign_datagrams += 1
            return None
        found = None
        for m in msgs:
            if m.get_msgId() != MSG_ACTUATORS:
                c.other_messages += 1
                check_full_scale(m, self._vehicle)  # raises FullScaleMismatch
                continue
            if want_usec is not None and m.time_usec != want_usec:
                c.stale_controls += 1
                continue
            try:
                a = self.actuators.decode(m)
            except Exception:
                c.malformed += 1
                continue
            if a.nonfinite:
                c.nonfinite_controls += 1
            if a.rejected:
                c.rejected_motor_commands += 1
            found = a
        return found

    def _send(self, frames_: list[bytes]) -> float:
        # One datagram per step (HIL_SENSOR last): one syscall here, one wake-up at the peer.
        # MAVLink over UDP allows several frames per datagram; PX4 and pymavlink parse them all.
        self.transport.send(b"".join(frames_))
        self.counters.sent_frames += len(frames_)
        if self._spin_s:
            self._spin_until = time.perf_counter() + self._spin_s
        return self.clock()

    def _encode(self, k: int) -> list[bytes]:
        sensors = self.plant.sample_sensors()
        reset = self._reset_pending
        self._reset_pending = False
        return self.encoder.step_frames(
            self.time_usec(k), self.state, sensors, self.home, self.gravity_mps2, reset
        )

    def _apply(self, a: Actuators | None) -> None:
        """Take step k with the controls `a` (None: zero inputs, disarmed)."""
        self.last_actuators = a
        self._advance(*self.actuators.step_inputs(a, self.dt_s))

    def _advance(self, u: Inputs, armed: bool) -> None:
        before = self.state
        self.state = self.plant.step(u, self.dt_s)
        self.counters.steps += 1
        self.k += 1
        if self._log is not None:
            self._write_log(before, u, armed)

    def _write_log(self, s: Any, u: Inputs, armed: bool) -> None:
        applied = getattr(self.state, "u_applied", u)
        row = (
            self.time_usec(self.k - 1) * 1e-6,
            *s.position_m,
            *s.velocity_mps,
            *s.euler_rad,
            *s.body_rate_radps,
            *u,
            *applied,
        )
        self._log.write(",".join(f"{v:.9g}" for v in row) + f",{int(armed)}\n")
        self._log_dirty = True


# --- adapters to the plant's attribute names (kept in one place) ----------------------------
def _plant_home(plant: Any) -> frames.GeoOrigin:
    scenario = getattr(plant, "scenario", None)
    home = getattr(scenario, "home", None) if scenario is not None else None
    if home is None:
        home = getattr(plant, "home", None)
    if isinstance(home, frames.GeoOrigin):
        return home
    if home is not None and hasattr(home, "origin"):
        return home.origin()
    return frames.GeoOrigin()


def _plant_gravity(plant: Any) -> float:
    vehicle = getattr(plant, "vehicle", None)
    g = getattr(vehicle, "gravity_mps2", None)
    return float(g) if g is not None else 9.81


def _plant_state(plant: Any) -> Any:
    state = getattr(plant, "state", None)
    if callable(state):
        state = state()
    if state is None:
        raise TypeError("the plant exposes no `state` (PlantState at the current time)")
    return state
