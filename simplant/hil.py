"""The plant's MAVLink HIL link: encode sensors and truth, decode actuators, lockstep/real time.

The wire contract is `docs/wire-contract.md` (plant <-> autopilot section); in short, per
exchange step k (t_k = k * dt, from 0):

    HIL_GPS (only when a fix is due), HIL_STATE_QUATERNION, ODOMETRY, HIL_SENSOR (last)
        plant -> peer, all stamped time_usec = t_k (us)
    HIL_ACTUATOR_CONTROLS with time_usec = t_k
        peer -> plant; its controls act over [t_k, t_k+1) while mode has the armed flag

Lockstep (default): the plant steps only after the answer for t_k arrived; without an answer
within `lockstep_timeout_s` it re-sends step k's datagrams (byte for byte) and keeps waiting.
Real time: the plant steps on the wall clock (absolute deadlines) with the latest controls;
controls older than `stale_controls_s` (or none) mean zero inputs.

The encoders are small functions of (state, sample) so tests can check every field; frames
and units go through `quadsil.frames` and `quadsil.wire` only. Nothing here does physics.
"""

from __future__ import annotations

import contextlib
import math
import os
import select
import socket
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink

from quadsil import frames, hilcodec, signing, wire

Vec3 = tuple[float, float, float]
Inputs = tuple[float, float, float, float]
ZERO_INPUTS: Inputs = (0.0, 0.0, 0.0, 0.0)

G0_MPS2 = 9.80665  # 1 g for the mG fields of HIL_STATE_QUATERNION (milli standard gravity)
PLANT_SYSTEM_ID = 1
PLANT_COMPONENT_ID = mavlink.MAV_COMP_ID_USER1  # 25; receivers must not filter on it
ODOMETRY_ESTIMATOR_TYPE = mavlink.MAV_ESTIMATOR_TYPE_MOCAP  # ground truth, as a mocap would
NAN = float("nan")
UNKNOWN_COVARIANCE: tuple[float, ...] = (NAN,) + (0.0,) * 20  # MAVLink: NaN first = unknown
UINT16_UNKNOWN = 65535
DRAIN_MAX = 64  # datagrams read per wake-up before deadlines and stop() are checked again
REORDER_WINDOW_US = 1_000_000  # real time: older controls within this window are reordered

_MSG_ACTUATORS = mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
_FAST_DECODE = {_MSG_ACTUATORS: hilcodec.HIL_ACTUATOR_CONTROLS}


class PlantLike(Protocol):
    """What the server needs from `simplant.plant.Plant` (duck-typed, so tests can stand in)."""

    def step(self, u_cmd: Sequence[float], dt_s: float) -> Any: ...

    def sample_sensors(self) -> Any: ...


# ============================================================================================
# encoding: plant state / sensor samples -> packed MAVLink 2 frames (bytes)
# ============================================================================================
def _i(x: float, lo: int, hi: int, unknown: int = 0) -> int:
    """Round to an integer field's range; NaN (a diverged plant) becomes `unknown`."""
    if x != x:
        return unknown
    if x <= lo:
        return lo
    if x >= hi:
        return hi
    return round(x)


def _i32(x: float) -> int:
    return _i(x, -2147483648, 2147483647)


def _i16(x: float) -> int:
    return _i(x, -32768, 32767)


def _u16(x: float) -> int:
    return _i(x, 0, 65534, UINT16_UNKNOWN)


@dataclass(frozen=True, slots=True)
class Truth:
    """Ground truth of one step in MAVLink's frames, SI floats (before integer scaling)."""

    q_ned_frd: tuple[float, float, float, float]  # (w, x, y, z), body FRD -> world NED
    rate_frd_radps: Vec3  # body FRD angular velocity
    position_ned_m: Vec3  # from the plant origin (home)
    velocity_ned_mps: Vec3
    velocity_frd_mps: Vec3  # the same velocity in body FRD (ODOMETRY's child frame)
    specific_force_frd_mps2: Vec3  # what an ideal accelerometer reads (hover: z = -g)
    lat_deg: float
    lon_deg: float
    alt_m: float  # AMSL


def truth_from_state(state: Any, home: frames.GeoOrigin, gravity_mps2: float) -> Truth:
    """PlantState (world ENU, body FLU, ZYX Euler) -> the truth fields, MAVLink frames."""
    phi, theta, psi = state.euler_rad
    r = frames.rotmat_internal(phi, theta, psi)  # rows: body FLU -> world ENU
    v_enu = state.velocity_mps
    a = state.accel_mps2
    f_enu = (a[0], a[1], a[2] + gravity_mps2)  # specific force = a - g, g = -g e3 in ENU
    v_flu = _rt_mul(r, v_enu)
    f_flu = _rt_mul(r, f_enu)
    ned = frames.enu_to_ned(state.position_m)
    lat, lon, alt = home.ned_to_geodetic(*ned)
    return Truth(
        q_ned_frd=frames.quat_ned_frd_from_internal((phi, theta, psi)),
        rate_frd_radps=frames.flu_to_frd(state.body_rate_radps),
        position_ned_m=ned,
        velocity_ned_mps=frames.enu_to_ned(v_enu),
        velocity_frd_mps=frames.flu_to_frd(v_flu),
        specific_force_frd_mps2=frames.flu_to_frd(f_flu),
        lat_deg=lat,
        lon_deg=lon,
        alt_m=alt,
    )


def _rt_mul(r: tuple[Vec3, Vec3, Vec3], v: Sequence[float]) -> Vec3:
    """R^T v for R given as rows (world -> body when R is body -> world)."""
    return (
        r[0][0] * v[0] + r[1][0] * v[1] + r[2][0] * v[2],
        r[0][1] * v[0] + r[1][1] * v[1] + r[2][1] * v[2],
        r[0][2] * v[0] + r[1][2] * v[1] + r[2][2] * v[2],
    )


class Encoder:
    """Packs the plant's outgoing messages. Owns the MAVLink sequence number (one per frame).

    Frames are packed by `quadsil.hilcodec` (byte-identical to pymavlink, several times
    faster); with signing on (`signing` set, see `quadsil.signing.apply`) pymavlink packs and
    signs them. Each encoder takes its message's values in the wire (size-sorted) order.
    """

    def __init__(
        self,
        system_id: int = PLANT_SYSTEM_ID,
        component_id: int = PLANT_COMPONENT_ID,
        estimator_type: int = ODOMETRY_ESTIMATOR_TYPE,
    ) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.estimator_type = estimator_type
        self.reset_counter = 0  # ODOMETRY.reset_counter: bumped on every plant (re)start

    def _pack(self, codec: hilcodec.MessageCodec, *wire_values: Any) -> bytes:
        mav = self.mav
        if mav.signing.sign_outgoing:
            buf = bytes(codec.cls(*codec.fields_from_wire(wire_values)).pack(mav))
        else:
            buf = codec.pack(mav.seq, mav.srcSystem, mav.srcComponent, *wire_values)
        mav.seq = (mav.seq + 1) & 0xFF
        return buf

    def hil_sensor(self, time_usec: int, imu: Any, reset: bool = False) -> bytes:
        """HIL_SENSOR from an ImuSample: SI units, body FRD; the reset bit if `reset`."""
        flags = int(imu.fields_updated) & 0xFFFFFFFF  # the plant may set the reset bit too
        if reset:
            flags |= wire.HIL_SENSOR_RESET
        return self._pack(
            hilcodec.HIL_SENSOR,
            time_usec,
            *imu.accel_frd_mps2,
            *imu.gyro_frd_radps,
            *imu.mag_frd_gauss,
            imu.abs_pressure_hpa,
            imu.diff_pressure_hpa,
            imu.pressure_alt_m,
            imu.temperature_c,
            flags,
            0,  # id
        )

    def hil_gps(self, time_usec: int, gps: Any) -> bytes:
        """HIL_GPS from a GpsSample: degE7, mm AMSL, cm, cm/s NED, cdeg."""
        vn, ve, vd = gps.vel_ned_mps
        speed = math.hypot(vn, ve)
        cog = math.degrees(math.atan2(ve, vn)) % 360.0 if speed > 0.0 else NAN
        return self._pack(
            hilcodec.HIL_GPS,
            time_usec,
            _i32(gps.lat_deg * 1e7),
            _i32(gps.lon_deg * 1e7),
            _i32(gps.alt_m * 1000.0),
            _u16(gps.eph_m * 100.0),
            _u16(gps.epv_m * 100.0),
            _u16(speed * 100.0),
            _i16(vn * 100.0),
            _i16(ve * 100.0),
            _i16(vd * 100.0),
            _i(cog * 100.0, 0, 35999, UINT16_UNKNOWN),
            _i(gps.fix_type, 0, 255),
            _i(gps.satellites_visible, 0, 254, 255),
            0,  # id
            0,  # yaw: not available
        )

    def hil_state_quaternion(self, time_usec: int, t: Truth) -> bytes:
        """HIL_STATE_QUATERNION: truth, q NED->FRD, FRD rates, degE7/mm, NED cm/s, FRD mG."""
        vn, ve, vd = t.velocity_ned_mps
        speed_cmps = _u16(math.sqrt(vn * vn + ve * ve + vd * vd) * 100.0)
        fx, fy, fz = t.specific_force_frd_mps2
        k = 1000.0 / G0_MPS2
        return self._pack(
            hilcodec.HIL_STATE_QUATERNION,
            time_usec,
            *t.q_ned_frd,
            *t.rate_frd_radps,
            _i32(t.lat_deg * 1e7),
            _i32(t.lon_deg * 1e7),
            _i32(t.alt_m * 1000.0),
            _i16(vn * 100.0),
            _i16(ve * 100.0),
            _i16(vd * 100.0),
            speed_cmps,  # no wind on the wire: airspeed = ground speed
            speed_cmps,
            _i16(fx * k),
            _i16(fy * k),
            _i16(fz * k),
        )

    def odometry(self, time_usec: int, t: Truth) -> bytes:
        """ODOMETRY: truth as full floats, LOCAL_NED position, BODY_FRD velocity and rates."""
        return self._pack(
            hilcodec.ODOMETRY,
            time_usec,
            *t.position_ned_m,
            *t.q_ned_frd,
            *t.velocity_frd_mps,
            *t.rate_frd_radps,
            *UNKNOWN_COVARIANCE,
            *UNKNOWN_COVARIANCE,
            mavlink.MAV_FRAME_LOCAL_NED,
            mavlink.MAV_FRAME_BODY_FRD,
            self.reset_counter & 0xFF,
            self.estimator_type,
            100,  # quality: truth is the best there is
        )

    def step_frames(
        self,
        time_usec: int,
        state: Any,
        sensors: Any,
        home: frames.GeoOrigin,
        gravity_mps2: float,
        reset: bool = False,
    ) -> list[bytes]:
        """All datagrams of one exchange step, in wire order (HIL_SENSOR last)."""
        out = []
        gps = getattr(sensors, "gps", None)
        if gps is not None:
            out.append(self.hil_gps(time_usec, gps))
        truth = truth_from_state(state, home, gravity_mps2)
        out.append(self.hil_state_quaternion(time_usec, truth))
        out.append(self.odometry(time_usec, truth))
        out.append(self.hil_sensor(time_usec, sensors.imu, reset))
        return out


# ============================================================================================
# decoding
# ============================================================================================
@dataclass(frozen=True, slots=True)
class Actuators:
    """One decoded HIL_ACTUATOR_CONTROLS."""

    time_usec: int
    inputs: Inputs  # (u1 N, u2..u4 body FLU), clamped to the limits; zero unless armed
    armed: bool
    lockstep: bool
    nonfinite: int  # NaN/inf entries among controls[0..3], each read as 0


def decode_actuators(msg: Any) -> Actuators:
    """HIL_ACTUATOR_CONTROLS -> Actuators via `quadsil.wire.inputs_from_controls`."""
    u, bad = wire.inputs_from_controls(msg.controls)
    armed = bool(msg.mode & wire.MAV_MODE_FLAG_SAFETY_ARMED)
    return Actuators(
        time_usec=int(msg.time_usec),
        inputs=u if armed else ZERO_INPUTS,
        armed=armed,
        lockstep=bool(msg.flags & wire.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP),
        nonfinite=bad,
    )


class DatagramParser:
    """Parses one UDP datagram at a time; every frame in it, or a count of what was wrong.

    A datagram is parsed on its own (a truncated frame is dropped with its datagram, so it can
    never swallow the next, good datagram). Bad CRC, bad prefix, truncation, unknown ids and
    anything pymavlink raises are counted as malformed, never raised.
    """

    def __init__(self) -> None:
        self.mav = mavlink.MAVLink(None)
        self.mav.robust_parsing = True
        self.malformed = 0

    def parse(self, data: bytes) -> list[Any]:
        mav = self.mav
        if not mav.signing.secret_key:  # HIL_ACTUATOR_CONTROLS by struct; the rest pymavlink
            frames_ = hilcodec.split_frames(data)
            if frames_ is not None:
                msgs = hilcodec.decode_fast(frames_, _FAST_DECODE)
                if msgs is not None:
                    return msgs
        try:
            msgs = mav.parse_buffer(data) or []
        except Exception:
            msgs = []
            self.malformed += 1
        if mav.buf_len():  # an incomplete frame left at the datagram's end
            self.malformed += 1
            mav.buf = bytearray()
            mav.buf_index = 0
            mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        good = []
        for m in msgs:
            if m._type == "BAD_DATA" or isinstance(m, mavlink.MAVLink_unknown):
                self.malformed += 1
            else:
                good.append(m)
        return good


# ============================================================================================
# statistics and counters
# ============================================================================================
class LatencyStats:
    """Histogram of durations with 1 us bins up to 100 ms (above: one overflow bin) plus the
    exact max; percentiles in us. O(1) per sample, fixed memory, fit for hours at 1 kHz."""

    NBINS = 100_000

    def __init__(self) -> None:
        self.bins = [0] * (self.NBINS + 1)
        self.count = 0
        self.max_us = 0.0
        self.sum_us = 0.0

    def add(self, seconds: float) -> None:
        us = seconds * 1e6
        if us < 0.0:
            us = 0.0
        i = int(us)
        self.bins[i if i < self.NBINS else self.NBINS] += 1
        self.count += 1
        self.sum_us += us
        if us > self.max_us:
            self.max_us = us

    def percentile(self, p: float) -> float:
        """p in [0, 100] -> duration in us (bin centre; the max for the top bin)."""
        if self.count == 0:
            return NAN
        rank = max(1, math.ceil(p / 100.0 * self.count))
        acc = 0
        for i, n in enumerate(self.bins):
            acc += n
            if acc >= rank:
                return min(i + 0.5, self.max_us) if i < self.NBINS else self.max_us
        return self.max_us

    def summary(self) -> dict[str, float]:
        if self.count == 0:
            return {"count": 0}
        return {
            "count": self.count,
            "mean": self.sum_us / self.count,
            "p50": self.percentile(50),
            "p90": self.percentile(90),
            "p99": self.percentile(99),
            "p999": self.percentile(99.9),
            "max": self.max_us,
        }


@dataclass
class HilCounters:
    """What the link saw. Printed at exit; read by tests and benchmarks."""

    steps: int = 0  # physics exchange steps taken
    sent_frames: int = 0
    resends: int = 0  # lockstep: step k re-sent after a timeout
    controls: int = 0  # HIL_ACTUATOR_CONTROLS accepted
    stale_controls: int = 0  # ignored: wrong/old time_usec (lockstep), reordered (real time)
    nonfinite_controls: int = 0  # messages with NaN/inf among controls[0..3] (read as 0)
    malformed: int = 0  # bad CRC, bad prefix, truncated, unknown id
    other_messages: int = 0  # valid MAVLink we do not use (HEARTBEAT, ...)
    late_steps: int = 0  # real time: sent more than half a period after the deadline
    zero_input_steps: int = 0  # real time: zero inputs because the controls went stale
    startup_steps: int = 0  # real time: zero inputs before the first controls arrived
    peer_changes: int = 0  # the peer's address changed (autopilot restarted)
    foreign_datagrams: int = 0  # valid MAVLink from someone else while the peer is alive
    round_trip: LatencyStats = field(default_factory=LatencyStats)  # HIL_SENSOR -> controls
    step_lag: LatencyStats = field(default_factory=LatencyStats)  # real time: send - deadline
    stepping_wall_s: float = 0.0  # wall time from the first step sent to the last one taken

    def summary(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            k: getattr(self, k)
            for k in (
                "steps",
                "sent_frames",
                "resends",
                "controls",
                "stale_controls",
                "nonfinite_controls",
                "malformed",
                "other_messages",
                "late_steps",
                "zero_input_steps",
                "startup_steps",
                "peer_changes",
                "foreign_datagrams",
            )
        }
        d["stepping_wall_s"] = round(self.stepping_wall_s, 6)
        d["round_trip_us"] = self.round_trip.summary()
        if self.step_lag.count:
            d["step_lag_us"] = self.step_lag.summary()
        return d


# ============================================================================================
# transport
# ============================================================================================
class UdpTransport:
    """`udpin:HOST:PORT` (bind, answer whoever spoke last) or `udpout:HOST:PORT` (send there).

    The peer address is learnt only from datagrams that held a valid MAVLink frame, so random
    bytes from elsewhere cannot redirect the stream.
    """

    def __init__(self, url: str) -> None:
        scheme, _, rest = url.partition(":")
        host, _, port = rest.rpartition(":")
        if not host or not port.isdigit():
            raise ValueError(f"link {url!r}: expected {scheme}:HOST:PORT")
        addr = (host, int(port))
        self.listen = scheme in ("udpin", "udp")
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        if self.listen:
            self.sock.bind(addr)
            self.peer: tuple[str, int] | None = None
        else:
            self.sock.bind(("127.0.0.1" if host.startswith("127.") else "0.0.0.0", 0))
            self.peer = (socket.gethostbyname(host), addr[1])
        self.sock.setblocking(False)
        self.fd = self.sock.fileno()
        self._last_from: Any = None
        self._peer_heard = 0.0

    @property
    def local_address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def recv(self) -> bytes | None:
        try:
            data, self._last_from = self.sock.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            return None
        except OSError:  # ICMP port unreachable from an earlier send, and the like
            return None
        return data

    def accept_peer(self, silent_s: float = 0.5) -> tuple[bool, bool]:
        """The last datagram was valid MAVLink from `_last_from`: (use it, peer changed).

        It is used if it comes from the peer, or if there is no peer yet, or if the peer has
        been silent for `silent_s` (it died; this is its restarted successor, which takes the
        link over). Anything else (a stray HEARTBEAT, a second autopilot, a forged
        HIL_ACTUATOR_CONTROLS) is ignored: it can neither take the link nor drive the vehicle.
        """
        now = time.monotonic()
        if not self.listen or self._last_from == self.peer:
            self._peer_heard = now
            return True, False
        if self.peer is None or now - self._peer_heard > silent_s:
            changed = self.peer is not None
            self.peer, self._peer_heard = self._last_from, now
            return True, changed
        return False, False

    def send(self, buf: bytes) -> None:
        if self.peer is not None:
            with contextlib.suppress(OSError):  # no listener yet, buffer full: UDP may drop
                self.sock.sendto(buf, self.peer)

    def close(self) -> None:
        self.sock.close()


class MavutilTransport:
    """Any other pymavlink connection string (tcp:, tcpin:, serial ...), via mavutil."""

    def __init__(self, url: str) -> None:
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection(url, dialect="common", autoreconnect=True)
        self.fd = getattr(self.conn, "fd", None)
        self.listen = False
        self.peer = url

    @property
    def local_address(self) -> Any:
        return self.peer

    def recv(self) -> bytes | None:
        try:
            data = self.conn.recv(65535)
        except Exception:
            return None
        return bytes(data) if data else None

    def accept_peer(self, silent_s: float = 0.5) -> tuple[bool, bool]:
        return True, False

    def send(self, buf: bytes) -> None:
        with contextlib.suppress(Exception):
            self.conn.write(buf)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.conn.close()


def open_transport(url: str) -> UdpTransport | MavutilTransport:
    scheme = url.partition(":")[0]
    if scheme in ("udpin", "udpout", "udp"):
        return UdpTransport(url)
    return MavutilTransport(url)


# ============================================================================================
# the server
# ============================================================================================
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
        self.home = _plant_home(plant)
        self.gravity_mps2 = _plant_gravity(plant)
        self.dt_s = 1.0 / self.config.rate_hz
        p_us = 1e6 / self.config.rate_hz
        self._period_us_int = int(p_us) if p_us == int(p_us) else 0
        self.transport: UdpTransport | MavutilTransport | None = None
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
        if self.transport.listen and self.transport.peer is None and not self._wait_for_peer():
            return self.counters
        t0 = time.monotonic()  # the peer is here: what follows is the stepping itself
        try:
            if self.config.realtime:
                self._run_realtime()
            else:
                self._run_lockstep()
        finally:
            self.counters.stepping_wall_s = time.monotonic() - t0
            if self._log is not None:
                self._log.flush()
        return self.counters

    # --- helpers -----------------------------------------------------------------------
    def time_usec(self, k: int) -> int:
        """Simulation time of exchange step k, us, from 0."""
        if self._period_us_int:
            return k * self._period_us_int
        return round(k * 1e6 / self.config.rate_hz)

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
        """Until the first valid MAVLink frame arrives (the autopilot speaks first)."""
        while not self._stop:
            if not self._wait(1.0):
                continue
            while not self._stop:
                data = self.transport.recv()
                if data is None:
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
            if m.get_msgId() != _MSG_ACTUATORS:
                c.other_messages += 1
                continue
            if want_usec is not None and m.time_usec != want_usec:
                c.stale_controls += 1
                continue
            try:
                a = decode_actuators(m)
            except Exception:
                c.malformed += 1
                continue
            if a.nonfinite:
                c.nonfinite_controls += 1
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

    # --- lockstep ----------------------------------------------------------------------
    def _run_lockstep(self) -> None:
        limit = self._steps_limit()
        timeout = self.config.lockstep_timeout_s
        c = self.counters
        tr = self.transport
        clock = self.clock
        while not self._stop and (limit is None or self.k < limit):
            t_usec = self.time_usec(self.k)
            packets = self._encode(self.k)
            sent_at = self._send(packets)
            deadline = sent_at + timeout
            got = None
            while got is None and not self._stop:
                now = clock()
                if now >= deadline:
                    if self.encoder.mav.signing.sign_outgoing:  # a fresh signature, or a replay
                        packets = [signing.resign(f, self.encoder.mav) for f in packets]
                    sent_at = self._send(packets)  # the same frames: never step unanswered
                    c.resends += 1
                    deadline = sent_at + timeout
                    continue
                if not self._wait(deadline - now):
                    continue
                for _ in range(DRAIN_MAX):  # bounded: a flood cannot starve re-sends or stop
                    data = tr.recv()
                    if data is None:
                        break
                    got = self._handle_datagram(data, t_usec)
                    if got is not None:
                        break
            if got is None:
                return
            c.round_trip.add(clock() - sent_at)
            c.controls += 1
            self.last_actuators = got
            self._advance(got.inputs, got.armed)

    # --- real time ---------------------------------------------------------------------
    def _run_realtime(self) -> None:
        """Period k: send step k at its deadline t0 + k dt; as soon as the answer for t_k
        arrives, integrate [t_k, t_k+1) with it and encode step k+1, so only the send waits
        for the next deadline. Without that answer by the deadline: the latest controls, or
        zero if they are stale."""
        limit = self._steps_limit()
        c = self.counters
        tr = self.transport
        clock = self.clock
        dt = self.dt_s
        late_after = 0.5 * dt
        stale_s = self.config.stale_controls_s
        sent_ring: dict[int, float] = {}
        latest: Actuators | None = None
        latest_at = -math.inf
        _tighten_timer_slack()
        packets = self._encode(self.k)
        t0 = clock()
        while not self._stop and (limit is None or self.k < limit):
            k = self.k
            t_usec = self.time_usec(k)
            sent_at = self._send(packets)
            lag = sent_at - (t0 + k * dt)
            c.step_lag.add(lag)
            if lag > late_after:
                c.late_steps += 1
            sent_ring[t_usec] = sent_at
            if len(sent_ring) > 64:
                sent_ring.pop(next(iter(sent_ring)))
            next_deadline = t0 + (k + 1) * dt  # absolute: lateness never accumulates
            stepped = False
            while not self._stop:
                remaining = next_deadline - clock()
                if remaining <= 0.0:
                    break
                if not self._wait(remaining):
                    continue
                for _ in range(DRAIN_MAX):  # bounded: a flood cannot hold up the deadline
                    data = tr.recv()
                    if data is None:
                        break
                    a = self._handle_datagram(data, None)
                    if a is None:
                        continue
                    now = clock()
                    if latest is not None and (
                        0 < latest.time_usec - a.time_usec <= REORDER_WINDOW_US
                    ):
                        c.stale_controls += 1  # reordered or duplicated late: keep the newer
                        continue
                    t_sent = sent_ring.pop(a.time_usec, None)
                    if t_sent is not None:
                        c.round_trip.add(now - t_sent)
                    c.controls += 1
                    latest, latest_at = a, now
                    if not stepped and a.time_usec == t_usec:
                        self.last_actuators = a
                        self._advance(a.inputs, a.armed)
                        packets = self._encode(self.k)
                        stepped = True
            if self._stop:
                return
            if not stepped:
                if latest is not None and clock() - latest_at <= stale_s:
                    u, armed = latest.inputs, latest.armed
                else:
                    u, armed = ZERO_INPUTS, False  # the autopilot is silent or gone
                    if latest is None:
                        c.startup_steps += 1  # no controls yet: the autopilot is starting
                    else:
                        c.zero_input_steps += 1
                self.last_actuators = latest
                self._advance(u, armed)
                packets = self._encode(self.k)


def _tighten_timer_slack() -> None:
    """Linux wakes sleepers up to 50 us late by default (timer slack); ask for 1 us so the
    real-time deadlines are met closely. Best effort: elsewhere nothing happens."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(29, 1000, 0, 0, 0)  # PR_SET_TIMERSLACK, ns
    except (OSError, AttributeError):
        pass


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
