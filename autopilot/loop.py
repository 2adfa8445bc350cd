"""The autopilot process's loop: sensor in -> estimate -> flight logic -> control -> actuators.

One thread, one `select()` over the plant, GCS and API sockets. The loop is driven by the
plant's sensor stream, as PX4's is: each HIL_SENSOR is fused on arrival; when the autopilot
clock reaches the next control tick (fixed rate, default 500 Hz) the flight logic and the
controller run; every HIL_SENSOR is answered by exactly one HIL_ACTUATOR_CONTROLS carrying its
time_usec (re-sending the held controls between ticks). In lockstep the autopilot clock is the
plant's time_usec; in real time it is this process's monotonic clock, with deadline accounting
(an expected sensor sample that has not arrived one period late counts as a missed deadline).
Ground-station traffic (heartbeats, streams, commands) lives on the wall clock.

`on_sensor` is the tick, in one place: `_control_tick` (before the send: estimate, flight
logic, controller), `_send_controls`, then `_after_tick` (everything else). The parts:
failsafe monitors (autopilot.failsafes), command handlers (autopilot.commands), GCS message
routing and offboard setpoints (autopilot.gcs_router), mission glue (autopilot.mission_glue).
docs/architecture.md says where a new feature goes.

Over 400 lines on purpose: the loop, the tick and the state they share are one unit, and what
runs before the send and what after must stay readable in one place; every other
responsibility is its own module.
"""

from __future__ import annotations

import functools
import math
import select
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from autopilot import failsafes
from autopilot.commands import CommandService
from autopilot.counters import Counters
from autopilot.estimation.base import EstimatorHealth
from autopilot.failsafes import Action
from autopilot.flight.logic import LANDED_IN_AIR, LANDED_ON_GROUND, Event, FlightLogic
from autopilot.flight.preflight import HEIGHT_NOT_STABLE, HeightSettle
from autopilot.gcs_router import GcsRouter, SetpointIntake
from autopilot.interfaces import Controller, Estimator, PlantLink, TelemetrySink, Timing
from autopilot.mavlink import plant_codec, streams
from autopilot.mavlink.gcs import GcsEndpoint, Identity
from autopilot.mavlink.mission_server import MissionServer
from autopilot.mavlink.params_server import ParamServer
from autopilot.mission_glue import MissionGlue
from autopilot.params import AutopilotParams
from autopilot.publisher import Publisher, Truth
from autopilot.types import ControlOutput, Inputs, Reference, VehicleState
from quadsil import frames, hilcodec, mav, wire
from quadsil.gcpolicy import LoopGc

# What we really support (AUTOPILOT_VERSION.capabilities).
CAPABILITIES = (
    2  # PARAM_FLOAT
    | 4  # MISSION_INT
    | 8  # COMMAND_INT
    | 128  # SET_POSITION_TARGET_LOCAL_NED
    | 16  # PARAM_ENCODE_BYTEWISE (ints carried bytewise in PARAM_VALUE, as PX4)
    | 8192  # MAVLINK2
)
HIL_SENSOR_RESET = wire.HIL_SENSOR_RESET
# Plant messages the loop itself needs decoded (HEARTBEAT, HIL_SENSOR, HIL_GPS for the GPS
# streams); each estimator adds its `consumes`; the link skips the rest undecoded.
PLANT_MESSAGES = frozenset({mav.MSG_HEARTBEAT, mav.MSG_HIL_SENSOR, mav.MSG_HIL_GPS})
HOUSEKEEPING_S = 0.005  # the GCS side needs no more, the lockstep loop does
MAV_TYPE_GCS = mav.MAV_TYPE_GCS

ZERO_U: Inputs = (0.0, 0.0, 0.0, 0.0)
# Real time: this many HIL_SENSORs waiting in one drain means the loop is behind (two is the
# plant sending a late step and the next at once): all but the newest are fused, not ticked.
BACKLOG_MIN = 3
# The longest step the controller's explicit-Euler states take at once (its fastest observer,
# L2 = 30 /s, stays well inside Euler's stability bound L dt < 2); the estimator clamps an IMU
# gap the same way.
MAX_CONTROL_DT_S = 0.02


def controller_dt_s(prev_t_s: float | None, t_s: float, period_s: float) -> float:
    """The time the controller's states must advance at this tick: the autopilot time since
    its last update (a lost sensor step, or backlog ones skipped in real time, make it 2-10
    periods), the period itself when on schedule (within 1 %: lockstep flights unchanged) or
    after a reset, and never more than MAX_CONTROL_DT_S. Advancing the observers one period
    for 4 ms of flight would read the missing 2 ms of response as a disturbance."""
    if prev_t_s is None:
        return period_s
    elapsed = t_s - prev_t_s
    if elapsed <= 0.0 or abs(elapsed - period_s) <= 0.01 * period_s:
        return period_s
    return min(elapsed, MAX_CONTROL_DT_S)


# What a HIL_SENSOR's time says (sensor_time_kind).
NEXT, DUPLICATE, STALE, RESTART = "next", "duplicate", "stale", "restart"
# A sample older than the latest by at most this is a late datagram of the same plant run; a
# plant that restarts without the reset bit (a foreign simulator) starts again near 0, far
# further back. 0.5 s: more than a loopback or LAN datagram is ever held (FaultProxy's reorder
# holds 20 ms), less than any restart.
STALE_WINDOW_US = 500_000


def sensor_time_kind(usec: int, last_usec: int, fields_updated: int) -> str:
    """How to take a HIL_SENSOR stamped `usec` after the latest fused one (`last_usec`, -1
    before the first): the same step again, a late copy of an earlier step, a restarted
    plant (the reset bit, or time far back), or the next sample."""
    if last_usec < 0:
        return NEXT
    if usec == last_usec:
        return DUPLICATE  # a re-sent first sample after a restart keeps its reset bit
    if fields_updated & HIL_SENSOR_RESET:
        return RESTART
    if usec < last_usec:
        return STALE if last_usec - usec <= STALE_WINDOW_US else RESTART
    return NEXT


@dataclass
class Autopilot:
    params: AutopilotParams
    estimator: Estimator
    controller: Controller
    flight: FlightLogic
    plant: PlantLink
    gcs: list[GcsEndpoint]
    lockstep: bool = True
    telemetry: TelemetrySink | None = None
    timing: Timing | None = None
    # Ground truth for telemetry only: a "truth" estimator built, once the flight estimator
    # has fixed its local origin, with that same origin, so the two compare in one frame.
    truth_factory: Callable[[Any], Estimator] | None = None
    counters: Counters = field(default_factory=Counters)
    controller_name: str = ""
    spin_s: float = 0.0  # lockstep: poll for the plant's next step this long before sleeping
    sysid: int = 1
    home: streams.Home | None = None
    mission: MissionServer | None = None  # attach_mission()
    param_server: ParamServer | None = None  # attach_params()
    last_gcs_heartbeat_wall: float | None = None
    # Called with the Autopilot after every control tick, after the send (the flight log).
    after_tick: list[Callable[[Any], None]] = field(default_factory=list)
    flight_log: Any = None  # autopilot.flightlog.FlightLog, with --log-dir (closed at exit)
    # --mixer: quadsil.mixer.Mixer; controls[0..3] are then motor commands, not the wrench
    mixer: Any = None
    _motor_commands: tuple[float, ...] | None = None  # --mixer: the last ones (controls[0..3])
    # the parts (built in __post_init__)
    router: GcsRouter = field(init=False)
    commands: CommandService = field(init=False)
    setpoints: SetpointIntake = field(init=False)
    monitors: failsafes.Monitors = field(default_factory=failsafes.Monitors)
    _glue: MissionGlue | None = None
    # the loop's own state
    truth: Truth = field(init=False)
    _publisher: Publisher | None = field(init=False)
    _t_s: float = 0.0
    _last_sensor_usec: int = -1
    _next_tick_s: float = 0.0
    _last_sensor_wall: float | None = None
    _last_sensor_rx: float = 0.0  # perf_counter at the last HIL_SENSOR (deadline accounting)
    _u_applied: Inputs = ZERO_U
    _motors_on: bool = False
    _last_out: ControlOutput | None = None
    _boot_wall: float = field(default_factory=time.monotonic)
    _autostarted: bool = False
    _plant_heard: bool = False
    _next_plant_hb: float = 0.0
    _full_scale_sent: tuple[float, float] | None = None  # the plant was told this full scale
    gc: LoopGc = field(default_factory=LoopGc)  # the collector out of the control window
    _last_imu: Any = None  # the latest ImuMeasurement (HIGHRES_IMU, SCALED_PRESSURE)
    _stop: bool = False
    _next_housekeeping: float = 0.0
    _health: EstimatorHealth | None = None
    _height: HeightSettle = field(default_factory=HeightSettle)  # pre-arm: settled height
    _reference: Reference | None = None
    _last_gps: Any = None
    _ctrl_t_s: float | None = None  # autopilot time of the last controller update (None: reset)

    def __post_init__(self) -> None:
        self.truth = Truth(self.truth_factory)
        tm = self.telemetry
        self._publisher = Publisher(tm, self.timing, self.lockstep) if tm is not None else None
        self.commands = CommandService(self, self.sysid, self.counters)
        self.setpoints = SetpointIntake(
            self.sysid, self.counters, self.estimator.state, self.flight.offboard_setpoint
        )
        r = self.router = GcsRouter()
        r.on("COMMAND_LONG", self.commands.handle)
        r.on("COMMAND_INT", self.commands.handle)
        r.on("SET_POSITION_TARGET_LOCAL_NED", self.setpoints.on_local_ned)
        r.on("SET_POSITION_TARGET_GLOBAL_INT", self.setpoints.on_global_int)
        r.on("HEARTBEAT", self._on_gcs_heartbeat)

    # --- wiring (autopilot/cli.py) ---------------------------------------------------------
    def attach_params(self, server: ParamServer) -> None:
        """Serve PARAM_* with `server` (its store's on_change calls `apply_params`)."""
        self.param_server = server
        self.router.on_prefix("PARAM_", lambda ep, msg, now: server.handle(msg, ep))
        self.router.add(server)

    def attach_mission(self, server: MissionServer) -> None:
        """Serve MISSION_* with `server` and fly its missions (AUTO.MISSION)."""
        self.mission = server
        glue = self._glue = MissionGlue(
            server, lambda: self.params, lambda: self.flight.reference, self.gcs, self.flight.events
        )
        self.flight.mission_progress = glue.on_progress
        self.flight.on_landed = glue.on_landed
        self.router.on_prefix("MISSION_", lambda ep, msg, now: server.handle(msg, ep, now))
        self.router.add(server)

    def apply_params(self, params: AutopilotParams) -> None:
        """New parameters (a PARAM_SET): in force from the next housekeeping pass or tick."""
        self.params = params
        self.flight.params = params.flight

    def replace_controller(self, controller: Controller, name: str) -> None:
        """Fly with `controller` from the next tick (new gains or another law)."""
        self.controller, self.controller_name = controller, name
        self._ctrl_t_s = None

    # --- clock ------------------------------------------------------------------------------
    @property
    def period_s(self) -> float:
        return 1.0 / self.params.loop.rate_hz

    def time_boot_ms(self) -> int:
        return int(self._t_s * 1000.0) & 0xFFFFFFFF

    @property
    def u_applied(self) -> Inputs:
        """The inputs last sent (u1 N, u2..u4 N m)."""
        return self._u_applied

    @property
    def services(self) -> list:
        """The self-contained GCS services (FTP, the log protocol): append to add one."""
        return self.router.services

    @property
    def failsafe(self) -> str | None:
        """The active failsafe, for zenoh `status` (None: none)."""
        return self.monitors.active

    # --- the loop ---------------------------------------------------------------------------
    def stop(self) -> None:
        self._stop = True

    def run(self, duration_wall_s: float | None = None) -> None:
        links = [self.plant, *(g.link for g in self.gcs)]
        fds = [lk.fileno() for lk in links]
        by_fd = dict(zip(fds, links, strict=True))
        endpoint = {id(g.link): g for g in self.gcs}
        end = None if duration_wall_s is None else time.monotonic() + duration_wall_s
        # Lockstep spin (`spin_s` > 0): after answering the plant, poll (select with no
        # timeout) instead of sleeping until its next step arrives or the window closes.
        spin_s = self.spin_s if self.lockstep else 0.0
        spin_until = 0.0
        self.gc.start()  # everything is built: freeze it, collect only after sends from now on
        try:
            self._loop(fds, by_fd, endpoint, end, spin_s, spin_until)
        finally:
            self.gc.stop()

    def _loop(self, fds: list[int], by_fd: dict, endpoint: dict, end: float | None,
              spin_s: float, spin_until: float) -> None:  # fmt: skip
        while not self._stop:
            now = time.monotonic()
            if end is not None and now >= end:
                break
            self._housekeeping(now)
            timeout = 0.0 if spin_s and time.perf_counter() < spin_until else 0.02
            try:
                ready, _, _ = select.select(fds, [], [], timeout)
            except InterruptedError:
                continue
            for fd in ready:
                link = by_fd[fd]
                if link is self.plant:
                    self.on_plant_messages(link.recv_all())
                    continue
                for msg in link.recv_all():
                    self.on_gcs_message(endpoint[id(link)], msg)
                if spin_s and link is self.plant:
                    spin_until = time.perf_counter() + spin_s

    def _housekeeping(self, now_wall: float) -> None:
        """The wall-clock side, at most every HOUSEKEEPING_S: plant hello, GCS streams, the
        services' ticks, the wall-clock failsafes."""
        if now_wall < self._next_housekeeping:
            return
        self._next_housekeeping = now_wall + HOUSEKEEPING_S
        # Until the plant has answered, and again when it has gone quiet (a restarted plant
        # waits for its peer to speak first), tell it where we are.
        quiet = self._last_sensor_wall is not None and now_wall - self._last_sensor_wall > 1.0
        full_scale = plant_codec.full_scale_of(self.controller)
        if (not self._plant_heard or quiet) and now_wall >= self._next_plant_hb:
            # the full scale first: the plant checks it before its first step
            plant_codec.send_full_scale(self.plant.mav, self.time_boot_ms(), *full_scale)
            self._full_scale_sent = full_scale
            self.plant.mav.heartbeat_send(
                mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, 0, 0, mav.MAV_STATE_STANDBY
            )
            self._next_plant_hb = now_wall + 0.5
        elif full_scale != self._full_scale_sent:
            plant_codec.send_full_scale(self.plant.mav, self.time_boot_ms(), *full_scale)
            self._full_scale_sent = full_scale
        if not self.lockstep:
            self._t_s = now_wall - self._boot_wall
        if self.gcs:
            # built at the first stream due in this pass, once for every link (most passes
            # send nothing: in lockstep they run every HOUSEKEEPING_S of wall time)
            ident, snap = self.identity(), functools.cache(self.snapshot)
            for g in self.gcs:
                g.streams(now_wall, ident, snap)
        self.router.tick(now_wall)
        fl, fs, m = self.flight, self.params.failsafe, self.monitors
        last_sp = self.setpoints.last_setpoint_s
        self._act(m.offboard.update(now_wall, last_sp, fl.mode, fl.armed, fs))
        self._act(m.gcs_link.update(now_wall, self.last_gcs_heartbeat_wall, self._flying(), fs))
        self._flush_events()
        self._act(m.sensors.update(now_wall, self._last_sensor_wall, fl.armed, self.lockstep,
                                   self.params.loop.sensor_timeout_s))  # fmt: skip

    def _act(self, action: Action | None) -> None:
        if action is None:
            return
        if action.text:
            self.flight.events.append(Event(action.severity, action.text))
        home = self.home.position_m[:2] if self.home is not None else (0.0, 0.0)
        failsafes.apply(action, self.flight, home)

    def _flying(self) -> bool:
        return self.flight.armed and self.flight.landed_state != LANDED_ON_GROUND

    def identity(self) -> Identity:
        return Identity(armed=self.flight.armed, mode=self.flight.mode)

    # --- plant side: the tick ---------------------------------------------------------------
    def on_plant_messages(self, msgs: list) -> None:
        """One drain of the plant link, in order. In real time, when BACKLOG_MIN or more
        HIL_SENSORs are waiting, all but the newest are backlog: fused (the filter wants every
        IMU sample) and answered with the controls in force, but not ticked. A tick per
        queued sample (~5x the cost of fusing it) is what kept a CPU-starved autopilot behind
        for good: its socket overflowed, the filter saw IMU gaps, and the controls it sent
        answered sensors 0.1-0.3 s old (docs/faults.md). Two at once is the plant catching up
        one late step: both ticked. In lockstep every step is ticked.
        (`backlog_sensors`; a late copy of an earlier step is `stale_sensors`.)"""
        newest = -1
        if not self.lockstep:
            idx = [i for i, m in enumerate(msgs) if m.get_type() == "HIL_SENSOR"]
            if len(idx) >= BACKLOG_MIN:
                newest = idx[-1]
        for i, msg in enumerate(msgs):
            self.on_plant_message(msg, backlog=i < newest and msg.get_type() == "HIL_SENSOR")

    def on_plant_message(self, msg: Any, backlog: bool = False) -> None:
        self._plant_heard = True
        kind = msg.get_type()
        if kind == "HIL_SENSOR":
            if backlog:
                self.on_backlog_sensor(msg)
            else:
                self.on_sensor(msg)
        elif kind == "HIL_GPS":
            self._last_gps = g = plant_codec.gps_from_hil_gps(msg)
            self.estimator.on_gps(g)
        elif kind == "HIL_STATE_QUATERNION":
            m = plant_codec.state_from_hil_state_quaternion(msg)
            self.estimator.on_state_quaternion(m)
            self.truth.on_state_quaternion(m, self.estimator.origin)
        elif kind == "ODOMETRY":
            self.estimator.on_odometry(plant_codec.odometry_from_msg(msg))

    def on_sensor(self, msg: Any) -> None:
        """One HIL_SENSOR: fuse it, run the control tick if one is due, answer, then the rest."""
        t_rx = time.perf_counter()
        usec = int(msg.time_usec)
        kind = sensor_time_kind(usec, self._last_sensor_usec, msg.fields_updated)
        if kind == DUPLICATE:
            # The plant re-sent a step (our answer was lost): answer again, fuse nothing.
            self.counters.duplicate_sensors += 1
            self._send_controls(usec)
            return
        if kind == STALE:
            # A late copy of an earlier step (reordered or delayed on the way): the plant has
            # moved on, so neither fuse it nor answer it.
            self.counters.stale_sensors += 1
            return
        if kind == RESTART:
            self._on_time_jump(usec)
        elif not self.lockstep and self._last_sensor_usec >= 0:
            # Real time: a sample arriving more than one control period later than the plant's
            # own clock says it should, after the previous one, is a missed deadline.
            late_s = (t_rx - self._last_sensor_rx) - (usec - self._last_sensor_usec) * 1e-6
            if late_s > self.period_s:
                self.counters.deadline_misses += 1
        self._last_sensor_rx = t_rx
        self._last_sensor_usec = usec
        self._last_sensor_wall = time.monotonic()
        self.counters.sensors += 1
        if self.lockstep:
            self._t_s = usec * 1e-6
        t_est0 = time.perf_counter()
        self._last_imu = plant_codec.imu_from_hil_sensor(msg)
        self.estimator.on_imu(self._last_imu)
        est_us = (time.perf_counter() - t_est0) * 1e6
        t = usec * 1e-6
        tick = t + 1e-9 >= self._next_tick_s
        if tick:
            # --- before the send: only what the inputs depend on ---
            state, out = self._control_tick(t)
            self._next_tick_s = max(self._next_tick_s + self.period_s, t + 0.5 * self.period_s)
        self._send_controls(usec)
        s2a_us = (time.perf_counter() - t_rx) * 1e6
        # --- after the send: in lockstep the plant integrates meanwhile. Decisions taken here
        # take effect from the next tick (2 ms at 500 Hz).
        if tick:
            self._after_tick(t, state, out, est_us, t_rx)
        if self.timing is not None:
            self.timing.add("sensor_to_actuator_us", s2a_us)
        self.gc.after_send()  # the collector's turn, on schedule (quadsil.gcpolicy)

    def on_backlog_sensor(self, msg: Any) -> None:
        """Real time, newer HIL_SENSORs already queued: fuse this one and answer it with the
        controls in force (every sample is answered), no control tick."""
        usec = int(msg.time_usec)
        if sensor_time_kind(usec, self._last_sensor_usec, msg.fields_updated) != NEXT:
            self.on_sensor(msg)  # a re-send, a late copy or a restart: the full path decides
            return
        t_rx = self._last_sensor_rx = time.perf_counter()
        self._last_sensor_usec = usec
        self._last_sensor_wall = time.monotonic()
        self.counters.sensors += 1
        self.counters.backlog_sensors += 1
        self._last_imu = plant_codec.imu_from_hil_sensor(msg)
        self.estimator.on_imu(self._last_imu)
        self._send_controls(usec)
        if self.timing is not None:  # every answer timed; this one's is fusion and send only
            self.timing.add("sensor_to_actuator_us", (time.perf_counter() - t_rx) * 1e6)

    def _on_time_jump(self, usec: int) -> None:
        self.counters.time_jumps += 1
        was_flying = self.flight.armed
        self.estimator.reset()
        self.controller.reset()
        self._ctrl_t_s = None
        self.truth.reset()
        self._next_tick_s = usec * 1e-6
        if was_flying:
            self.flight.disarm(force=True)
            self.flight.events.append(
                Event(mav.SEV_CRITICAL, "Failsafe: plant time jumped, disarmed")
            )

    def _control_tick(self, t: float) -> tuple[VehicleState, Any]:
        """The control path, before the inputs are sent: estimate, flight logic, controller."""
        self.counters.control_ticks += 1
        state: VehicleState = self.estimator.state()
        out = self.flight.update(t, state, self._u_applied[0])
        if out.reset_controller:
            self.controller.reset()
            self._ctrl_t_s = None
        if not out.motors_on:
            self._motors_on = False
            self._u_applied = ZERO_U
            self._last_out = None
            self._ctrl_t_s = None
        else:
            t0 = time.perf_counter()
            dt = controller_dt_s(self._ctrl_t_s, t, self.period_s)
            self._ctrl_t_s = t
            co = self.controller.update(t, state, out.reference, dt)
            if self.timing is not None:
                self.timing.add("controller_us", (time.perf_counter() - t0) * 1e6)
            u = co.u_applied
            if not all(map(math.isfinite, u)):  # map: no generator frame per tick
                # Never send a NaN to the actuators: hover thrust level, no moments, and land.
                self.counters.nonfinite_outputs += 1
                self.controller.reset()
                self._ctrl_t_s = None
                u = (self.flight.hover_thrust_n, 0.0, 0.0, 0.0)
                self.flight.failsafe_land("controller output not finite")
            if self.mixer is not None:
                u = self._mix(u)
            self._motors_on = True
            self._u_applied = u
            self._last_out = co
        self._reference = out.reference if out.motors_on else None
        return state, out

    def _mix(self, u: Inputs) -> Inputs:
        """--mixer: the four motor commands for u (sent next) and the wrench they make, which
        the controller takes as the applied inputs (its anti-windup and observers), as PX4's
        rate controller takes the control allocator's saturation."""
        thrusts = self.mixer.thrusts(u)
        self._motor_commands = self.mixer.commands_for(thrusts)
        achieved = self.mixer.wrench(thrusts)
        applied = getattr(self.controller, "applied", None)
        if applied is not None:
            applied(achieved)
        return achieved

    def _send_controls(self, usec: int) -> None:
        on = self.flight.armed and self._motors_on
        if self.mixer is not None:  # four motor commands (docs/wire-contract.md, quad_x)
            controls, mode, flags = plant_codec.motor_fields(
                self._motor_commands if on else None, on, self.lockstep
            )
        else:
            controls, mode, flags = plant_codec.actuator_fields(
                self._u_applied, on, self.lockstep, *plant_codec.full_scale_of(self.controller)
            )
        # wire order: time_usec, flags, controls[16], mode
        self.plant.send_fast(hilcodec.HIL_ACTUATOR_CONTROLS, usec, flags, *controls, mode)

    def _after_tick(self, t: float, state: VehicleState, out, est_us: float, t_rx: float) -> None:
        """After the send: the controller's state advance, the tick's failsafes (estimator
        health, geofence), mission progress, home, autostart, telemetry (as PX4's commander
        and loggers run beside the rate controller, not in its path)."""
        self.controller.finish()
        if self.timing is not None:
            self.timing.add("estimator_us", est_us)
            self.timing.tick(t if self.lockstep else t_rx)
        health = self._health = self.estimator.health()
        self._act(failsafes.estimator_action(health.valid, health.reason, self.flight.armed))
        home = self.home.position_m if self.home is not None else (0.0, 0.0, 0.0)
        gf = self.params.geofence
        self._act(self.monitors.geofence.update(state.position_m, home, self._flying(), gf))
        if self._glue is not None:
            self._glue.after_tick(state.position_m, self.flight.mode)
        if not self.flight.armed:
            self._height.update(t, state.position_m[2])
        if self.home is None and health.valid and not self.flight.armed:
            self.set_home()  # PX4: home is the first valid global position, reset at arming
        self._maybe_autostart(health.valid)
        if self._publisher is not None:
            self._publisher.tick(
                t, state, out, self._last_out, health, self.failsafe, self.flight.armed,
                self.estimator.name, self.controller_name, self._truth_state,
                self.home.position_m if self.home is not None else None,
            )  # fmt: skip
        for hook in self.after_tick:
            hook(self)

    def _maybe_autostart(self, est_ok: bool) -> None:
        name = self.params.flight.autostart_trajectory
        if not name or self._autostarted or not est_ok:
            return
        self._autostarted = True
        self.flight.arm(True, force=True)
        self.flight.landed_state = LANDED_IN_AIR
        ok, why = self.flight.start_trajectory(
            name, absolute=True, **self.params.flight.autostart_params
        )
        if not ok:
            self.flight.events.append(Event(mav.SEV_ERROR, f"Autostart failed: {why}"))

    def _truth_state(self) -> VehicleState | None:
        return self.truth.state(self.plant, self.estimator.origin)

    def close(self) -> None:
        self.router.close()
        if self.telemetry is not None:
            self.telemetry.close()
        for lk in (self.plant, *(g.link for g in self.gcs)):
            lk.close()

    # --- ground-station side ----------------------------------------------------------------
    def on_gcs_message(self, ep: GcsEndpoint, msg: Any) -> None:
        self.router.route(ep, msg, time.monotonic())
        self._flush_events()

    def _on_gcs_heartbeat(self, ep: GcsEndpoint, msg: Any, now_wall: float) -> None:
        if msg.type == MAV_TYPE_GCS:
            self.last_gcs_heartbeat_wall = now_wall

    def snapshot(self) -> streams.Snapshot:
        health = self._health
        return streams.Snapshot(
            time_boot_ms=self.time_boot_ms(),
            time_usec=int(self._t_s * 1e6),
            armed=self.flight.armed,
            mode=self.flight.mode,
            landed_state=self.flight.landed_state,
            state=self.estimator.state(),
            estimate_ok=health.valid if health is not None else False,
            origin=self.estimator.origin,
            home=self.home,
            reference=self._reference,
            gps=self._last_gps,
            mission_seq=self.mission.current_seq if self.mission is not None else 0,
            mission_total=self.mission.count if self.mission is not None else 0,
            traj_progress=self.flight.trajectory_progress(),
            sensors_ok=self._last_sensor_wall is not None,
            capabilities=CAPABILITIES,
            prearm_ok=self._height.settled,  # with estimate_ok: what arming checks (estimate_ok())
            extra=streams.stream_inputs(
                self._last_imu,
                self._truth_state,  # called only when HIL_STATE_QUATERNION is due
                self._u_applied,
                self.flight.armed and self._motors_on,
            ),
        )

    @property
    def last_output(self) -> ControlOutput | None:
        """The latest control tick's controller output; None while the motors are off (the
        flight log's inputs and controller internals)."""
        return self._last_out

    # --- what command handlers see (autopilot.commands.Vehicle) -----------------------------
    def estimate_ok(self) -> bool:
        """Healthy, and (PX4's "height estimate not stable" pre-arm check) its height
        settled over the last second: home is set from it at arming."""
        return self._health is not None and self._health.valid and self._height.settled

    def estimate_reason(self) -> str:
        if self._health is None:
            return "no sensor data yet"
        return self._health.reason if not self._health.valid else HEIGHT_NOT_STABLE

    def request_from_services(self, ep: GcsEndpoint, msg_id: int) -> bool:
        return self.router.request(ep, msg_id, self.time_boot_ms())

    def offboard_alive(self) -> bool:
        return self.setpoints.alive(time.monotonic())

    def mission_factory(self) -> Callable[[], Any] | None:
        return self._glue.factory() if self._glue is not None else None

    def set_home(self) -> None:
        origin = self.estimator.origin
        st = self.estimator.state()
        if origin is None:
            return
        n, e, d = frames.enu_to_ned(st.position_m)
        lat, lon, alt = origin.ned_to_geodetic(n, e, d)
        self.home = streams.Home(st.position_m, st.euler_rad[2], lat, lon, alt)

    def inside_fence(self, p_enu: tuple[float, float, float]) -> bool:
        home = self.home.position_m if self.home is not None else (0.0, 0.0, 0.0)
        return failsafes.inside_fence(p_enu, home, self.params.geofence)

    def _flush_events(self) -> None:
        ev = self.flight.events
        while ev:
            e = ev.pop(0)
            for g in self.gcs:
                g.statustext(e.severity, e.text)
