"""The autopilot process's core: sensor in -> estimate -> flight logic -> control -> actuators.

One thread, one `select()` over the plant, GCS and API sockets. The loop is driven by the
plant's sensor stream, as PX4's is: each HIL_SENSOR is fused on arrival; when the autopilot
clock reaches the next control tick (fixed rate, default 500 Hz) the flight logic and the
controller run; every HIL_SENSOR is answered by exactly one HIL_ACTUATOR_CONTROLS carrying its
time_usec (re-sending the held controls between ticks). In lockstep the autopilot clock is the
plant's time_usec; in real time it is this process's monotonic clock, with deadline accounting
(an expected sensor sample that has not arrived one period late counts as a missed deadline).
Ground-station traffic (heartbeats, streams, commands) lives on the wall clock.
"""

from __future__ import annotations

import math
import select
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from autopilot import telemetry_schema as schema
from autopilot.flight import offboard
from autopilot.flight.logic import LANDED_IN_AIR, LANDED_ON_GROUND, Event, FlightLogic
from autopilot.flight.mission import mission_trajectory
from autopilot.mavlink import plant_codec, streams
from autopilot.mavlink.gcs import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
    GcsEndpoint,
    Identity,
)
from autopilot.mavlink.link import Link
from autopilot.params import AutopilotParams
from autopilot.types import ControlOutput, Inputs, VehicleState
from quadsil import frames, hilcodec, px4modes

# Command ids from pymavlink's common dialect (one source for the numbers);
# MAV_CMD_USER_1 (31010) is quadsil's "fly a library trajectory".
MAV_CMD_USER_1 = mavlink2.MAV_CMD_USER_1
# MAV_FRAME_GLOBAL(_INT), _RELATIVE_ALT(_INT), _TERRAIN_ALT(_INT). The simulated ground is flat
# at home altitude, so terrain-relative altitudes are home-relative.
GLOBAL_FRAMES = (0, 3, 5, 6, 10, 11)
RELATIVE_ALT_FRAMES = (3, 6, 10, 11)
# What we really support (AUTOPILOT_VERSION.capabilities).
CAPABILITIES = (
    2  # PARAM_FLOAT
    | 4  # MISSION_INT
    | 8  # COMMAND_INT
    | 128  # SET_POSITION_TARGET_LOCAL_NED
    | 16  # PARAM_ENCODE_BYTEWISE (ints carried bytewise in PARAM_VALUE, as PX4)
    | 8192  # MAVLINK2
)
ARM_FORCE_MAGIC = 21196
HIL_SENSOR_RESET = 1 << 31
HIL_STATE_QUATERNION_ID = 115
# Plant messages the core itself needs decoded (HEARTBEAT, HIL_SENSOR, HIL_GPS for the GPS
# streams); each estimator adds its `consumes`; the link skips the rest undecoded.
PLANT_MESSAGES = frozenset({0, 107, 113})

ZERO_U: Inputs = (0.0, 0.0, 0.0, 0.0)


@dataclass
class Counters:
    sensors: int = 0
    duplicate_sensors: int = 0
    time_jumps: int = 0
    control_ticks: int = 0
    deadline_misses: int = 0
    nonfinite_outputs: int = 0
    commands: int = 0
    rejected_commands: int = 0
    duplicate_commands: int = 0
    setpoints: int = 0
    rejected_setpoints: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass
class Autopilot:
    params: AutopilotParams
    estimator: Any
    controller: Any
    flight: FlightLogic
    plant: Link
    gcs: list[GcsEndpoint]
    lockstep: bool = True
    telemetry: Any = None
    timing: Any = None
    # Ground truth for telemetry only: a "truth" estimator built, once the flight estimator
    # has fixed its local origin, with that same origin, so the two compare in one frame.
    truth_factory: Callable[[Any], Any] | None = None
    truth: Any = None
    counters: Counters = field(default_factory=Counters)
    controller_name: str = ""
    on_tick: Callable[[Autopilot], None] | None = None
    spin_s: float = 0.0  # lockstep: poll for the plant's next step this long before sleeping
    _plant_silence_told: bool = False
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
    _stop: bool = False
    _truth_seen: bool = False
    _last_imu: Any = None  # the latest ImuMeasurement (HIGHRES_IMU, SCALED_PRESSURE)
    _next_housekeeping: float = 0.0
    sysid: int = 1
    home: streams.Home | None = None
    mission: Any = None  # MissionServer (autopilot.mavlink.mission_server)
    param_server: Any = None  # ParamServer (autopilot.mavlink.params_server)
    # More GCS services (FTP + component metadata, the log protocol): each has
    # handle(ep, msg) -> bool, tick(now_wall), request(ep, msg_id, time_boot_ms) -> bool, close().
    services: list[Any] = field(default_factory=list)
    flight_log: Any = None  # FlightLog (autopilot.flightlog), with --log-dir
    _mission_run: Any = None  # the MissionTrajectory being flown
    _mission_t: float = 0.0
    last_gcs_heartbeat_wall: float | None = None
    failsafe: str | None = None  # the active failsafe, for zenoh `status` (None: none)
    _gcs_lost_wall: float | None = None
    _fence_breached: bool = False
    _health: Any = None
    _reference: Any = None
    _last_gps: Any = None
    _last_setpoint_wall: float | None = None
    _setpoint_warnings: dict[str, float] = field(default_factory=dict)
    _offboard_lost_wall: float | None = None
    _recent_commands: dict[tuple[int, int, int], tuple[list[float], int, float]] = field(
        default_factory=dict
    )

    # --- clock ----------------------------------------------------------------------------
    @property
    def period_s(self) -> float:
        return 1.0 / self.params.loop.rate_hz

    def time_boot_ms(self) -> int:
        return int(self._t_s * 1000.0) & 0xFFFFFFFF

    # --- the loop -------------------------------------------------------------------------
    def stop(self) -> None:
        self._stop = True

    def run(self, duration_wall_s: float | None = None) -> None:
        links = [self.plant, *(g.link for g in self.gcs)]
        fds = [lk.fileno() for lk in links]
        by_fd = dict(zip(fds, links, strict=True))
        end = None if duration_wall_s is None else time.monotonic() + duration_wall_s
        # Lockstep spin (`spin_s` > 0): after answering the plant, poll (select with no
        # timeout) instead of sleeping until its next step arrives or the window closes.
        spin_s = self.spin_s if self.lockstep else 0.0
        spin_until = 0.0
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
                for msg in link.recv_all():
                    if link is self.plant:
                        self.on_plant_message(msg)
                    else:
                        self.on_gcs_message(self._endpoint(link), msg)
                if spin_s and link is self.plant:
                    spin_until = time.perf_counter() + spin_s

    def _endpoint(self, link: Link) -> GcsEndpoint:
        for g in self.gcs:
            if g.link is link:
                return g
        raise KeyError(link.name)

    def _housekeeping(self, now_wall: float) -> None:
        # At most every 5 ms of wall time: the GCS side needs no more, the lockstep loop does.
        if now_wall < self._next_housekeeping:
            return
        self._next_housekeeping = now_wall + 0.005
        # Until the plant has answered, and again when it has gone quiet (a restarted plant
        # waits for its peer to speak first), tell it where we are.
        quiet = self._last_sensor_wall is not None and now_wall - self._last_sensor_wall > 1.0
        full_scale = plant_codec.full_scale_of(self.controller)
        if (not self._plant_heard or quiet) and now_wall >= self._next_plant_hb:
            # the full scale first: the plant checks it before its first step
            plant_codec.send_full_scale(self.plant.mav, self.time_boot_ms(), *full_scale)
            self._full_scale_sent = full_scale
            self.plant.mav.heartbeat_send(2, 12, 0, 0, 3)
            self._next_plant_hb = now_wall + 0.5
        elif full_scale != self._full_scale_sent:
            plant_codec.send_full_scale(self.plant.mav, self.time_boot_ms(), *full_scale)
            self._full_scale_sent = full_scale
        if not self.lockstep:
            self._t_s = now_wall - self._boot_wall
        ident = self.identity()
        if self.gcs:
            snap = self.snapshot()
            for g in self.gcs:
                g.streams(now_wall, ident, snap)
        if self.param_server is not None:
            self.param_server.tick(now_wall)
        if self.mission is not None:
            self.mission.tick(now_wall)
        for sv in self.services:
            sv.tick(now_wall)
        self._check_offboard(now_wall)
        self._check_gcs_link(now_wall)
        self._flush_events()
        timeout = self.params.loop.sensor_timeout_s
        silent = self._last_sensor_wall is not None and (
            now_wall - self._last_sensor_wall > max(timeout, 1.0 if self.lockstep else timeout)
        )
        if silent and self.lockstep:
            # Lockstep: simulated time stops with the plant (as PX4's lockstep clock does), so
            # nothing can happen to the vehicle meanwhile; landing on a wall-clock silence
            # would make the flight depend on the machine's load. Say it, once per silence; a
            # restarted plant is caught by its time jump.
            if not self._plant_silence_told and self.flight.armed:
                self._plant_silence_told = True
                self.flight.events.append(Event(4, "Plant silent: simulation paused"))
        elif silent and self.flight.armed:
            self.flight.failsafe_land("sensor stream lost")
        if not silent:
            self._plant_silence_told = False

    def identity(self) -> Identity:
        return Identity(armed=self.flight.armed, mode=self.flight.mode)

    # --- plant side -----------------------------------------------------------------------
    def on_plant_message(self, msg) -> None:
        self._plant_heard = True
        kind = msg.get_type()
        if kind == "HIL_SENSOR":
            self._on_sensor(msg)
        elif kind == "HIL_GPS":
            self._last_gps = g = plant_codec.gps_from_hil_gps(msg)
            self.estimator.on_gps(g)
        elif kind == "HIL_STATE_QUATERNION":
            m = plant_codec.state_from_hil_state_quaternion(msg)
            self.estimator.on_state_quaternion(m)
            self._on_truth(m)
        elif kind == "ODOMETRY":
            self.estimator.on_odometry(plant_codec.odometry_from_msg(msg))

    def _on_sensor(self, msg) -> None:
        t_rx = time.perf_counter()
        usec = int(msg.time_usec)
        if usec == self._last_sensor_usec:
            # The plant re-sent a step (our answer was lost): answer again, fuse nothing.
            self.counters.duplicate_sensors += 1
            self._send_controls(usec)
            return
        if usec < self._last_sensor_usec or (
            msg.fields_updated & HIL_SENSOR_RESET and self._last_sensor_usec >= 0
        ):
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
            state, out = self._control_tick(t)
            self._next_tick_s = max(self._next_tick_s + self.period_s, t + 0.5 * self.period_s)
        self._send_controls(usec)
        s2a_us = (time.perf_counter() - t_rx) * 1e6
        # Everything below waits until the inputs are on the wire: in lockstep the plant
        # integrates meanwhile. Its decisions take effect from the next tick (2 ms at 500 Hz).
        if tick:
            self._after_tick(t, state, out, est_us, t_rx)
        if self.timing is not None:
            self.timing.add("sensor_to_actuator_us", s2a_us)

    def _on_time_jump(self, usec: int) -> None:
        self.counters.time_jumps += 1
        was_flying = self.flight.armed
        self.estimator.reset()
        self.controller.reset()
        self.truth, self._truth_seen = None, False
        self._next_tick_s = usec * 1e-6
        if was_flying:
            self.flight.disarm(force=True)
            self.flight.events.append(Event(2, "Failsafe: plant time jumped, disarmed"))

    def _control_tick(self, t: float) -> tuple[VehicleState, Any]:
        """The control path, before the inputs are sent: estimate, flight logic, controller."""
        self.counters.control_ticks += 1
        state: VehicleState = self.estimator.state()
        out = self.flight.update(t, state, self._u_applied[0])
        if out.reset_controller:
            self.controller.reset()
        if not out.motors_on:
            self._motors_on = False
            self._u_applied = ZERO_U
            self._last_out = None
        else:
            t0 = time.perf_counter()
            co = self.controller.update(t, state, out.reference, self.period_s)
            if self.timing is not None:
                self.timing.add("controller_us", (time.perf_counter() - t0) * 1e6)
            u = co.u_applied
            if not all(math.isfinite(v) for v in u):
                # Never send a NaN to the actuators: hover thrust level, no moments, and land.
                self.counters.nonfinite_outputs += 1
                self.controller.reset()
                u = (self.flight.hover_thrust_n, 0.0, 0.0, 0.0)
                self.flight.failsafe_land("controller output not finite")
            self._motors_on = True
            self._u_applied = u
            self._last_out = co
        self._reference = out.reference if out.motors_on else None
        return state, out

    def _after_tick(self, t: float, state: VehicleState, out, est_us: float, t_rx: float) -> None:
        """After the send: the controller's state advance, estimator health and the failsafes
        that follow from it, geofence, home, autostart, telemetry (as PX4's commander and
        loggers run beside the rate controller, not in its path)."""
        finish = getattr(self.controller, "finish", None)
        if finish is not None:
            finish()
        if self.timing is not None:
            self.timing.add("estimator_us", est_us)
            self.timing.tick(t if self.lockstep else t_rx)
        health = self._health = self.estimator.health()
        if not health.valid and self.flight.armed:
            self.flight.failsafe_land(f"estimator: {health.reason}")
        self._check_fence(state)
        if self.home is None and health.valid and not self.flight.armed:
            self._set_home()  # PX4: home is the first valid global position, reset at arming
        self._maybe_autostart(health.valid)
        self._publish(t, state, out, health)
        if self.on_tick is not None:
            self.on_tick(self)

    def _publish(self, t: float, state: VehicleState, out, health) -> None:
        tm = self.telemetry
        if tm is None:
            return
        if tm.should_publish("state", t):
            tm.publish("state", t, schema.state_payload(state, self._truth(), self.estimator.name))
        if tm.should_publish("reference", t):
            tm.publish("reference", t, schema.reference_payload(out.reference, out.mode))
        co = self._last_out
        if co is not None:
            if tm.should_publish("control", t):
                tm.publish("control", t, schema.control_payload(co, self.controller_name))
            if tm.should_publish("observer", t):
                tm.publish("observer", t, schema.observer_payload(co, self.controller_name))
        if self.timing is not None and tm.should_publish("timing", t):
            tm.publish("timing", t, self.timing.payload())
        failsafe = self.failsafe or (None if health.valid else f"estimator: {health.reason}")
        tm.publish(
            "status",
            t,
            schema.status_payload(
                self.flight.armed, self.flight.mode, failsafe, health.valid, self.lockstep
            ),
        )

    def _on_truth(self, m) -> None:
        if self.truth is None and self.truth_factory is not None:
            origin = self.estimator.origin
            if origin is not None:
                self.truth = self.truth_factory(origin)
        if self.truth is not None:
            self.truth.on_state_quaternion(m)
            self._truth_seen = True

    def _truth(self) -> VehicleState | None:
        # When the estimator does not use HIL_STATE_QUATERNION the link skips decoding it
        # each step; decode the latest one only now, at the telemetry rate.
        decode_latest = getattr(self.plant, "decode_latest", None)
        if decode_latest is not None:
            msg = decode_latest(HIL_STATE_QUATERNION_ID)
            if msg is not None:
                self._on_truth(plant_codec.state_from_hil_state_quaternion(msg))
        return None if self.truth is None or not self._truth_seen else self.truth.state()

    def close(self) -> None:
        for sv in self.services:
            sv.close()
        if self.telemetry is not None:
            self.telemetry.close()
        for lk in (self.plant, *(g.link for g in self.gcs)):
            lk.close()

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
            self.flight.events.append(Event(3, f"Autostart failed: {why}"))

    def _send_controls(self, usec: int) -> None:
        controls, mode, flags = plant_codec.actuator_fields(
            self._u_applied,
            self.flight.armed and self._motors_on,
            self.lockstep,
            *plant_codec.full_scale_of(self.controller),
        )
        send_fast = getattr(self.plant, "send_fast", None)
        if send_fast is not None:  # wire order: time_usec, flags, controls[16], mode
            send_fast(hilcodec.HIL_ACTUATOR_CONTROLS, usec, flags, *controls, mode)
        else:
            self.plant.mav.hil_actuator_controls_send(usec, controls, mode, flags)

    # --- ground-station side --------------------------------------------------------------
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
            extra=streams.stream_inputs(
                self._last_imu,
                self._truth,  # called only when HIL_STATE_QUATERNION is due
                self._u_applied,
                self.flight.armed and self._motors_on,
            ),
        )

    def on_gcs_message(self, ep: GcsEndpoint, msg) -> None:
        kind = msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._on_command(ep, msg)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._on_setpoint(ep, msg)
        elif kind == "SET_POSITION_TARGET_GLOBAL_INT":
            if msg.target_system in (0, self.sysid):  # not supported: refused, and said so
                self._refuse_setpoint(ep, "GLOBAL_INT unsupported")
        elif kind == "HEARTBEAT":
            if msg.type == 6:  # MAV_TYPE_GCS
                self.last_gcs_heartbeat_wall = time.monotonic()
        elif kind.startswith("PARAM_") and self.param_server is not None:
            self.param_server.handle(msg, ep)
        elif kind.startswith("MISSION_") and self.mission is not None:
            self.mission.handle(msg, ep, time.monotonic())
        else:
            for sv in self.services:
                if sv.handle(ep, msg):
                    break

    def _on_setpoint(self, ep: GcsEndpoint, msg) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        st = self.estimator.state()
        sp = offboard.decode(
            int(msg.type_mask),
            int(msg.coordinate_frame),
            (msg.x, msg.y, msg.z),
            (msg.vx, msg.vy, msg.vz),
            (msg.afx, msg.afy, msg.afz),
            msg.yaw,
            msg.yaw_rate,
            st.position_m,
            st.euler_rad[2],
        )
        if isinstance(sp, str):
            self._refuse_setpoint(ep, sp)
            return
        self.counters.setpoints += 1
        self._last_setpoint_wall = time.monotonic()
        self.flight.offboard_setpoint(sp)

    def _refuse_setpoint(self, ep: GcsEndpoint, why: str) -> None:
        self.counters.rejected_setpoints += 1
        now = time.monotonic()
        key = why.split(":")[0]  # the kind of refusal, without the values
        if now - self._setpoint_warnings.get(key, -math.inf) > 2.0:  # not one per message
            self._setpoint_warnings[key] = now
            ep.statustext(4, f"Offboard setpoint refused: {why}")

    def offboard_alive(self, now_wall: float | None = None) -> bool:
        now = time.monotonic() if now_wall is None else now_wall
        return self._last_setpoint_wall is not None and now - self._last_setpoint_wall < 0.5

    def _check_gcs_link(self, now_wall: float) -> None:
        """PX4's data-link loss failsafe: no GCS heartbeat for COM_DL_LOSS_T (wall clock)
        while flying: hold, then after COM_FAIL_ACT_T the NAV_DLL_ACT action."""
        fs, fl = self.params.failsafe, self.flight
        last = self.last_gcs_heartbeat_wall
        if last is None or fs.gcs_loss_action == 0:
            return  # never heard a ground station, or the failsafe is disabled
        flying = fl.armed and fl.landed_state != LANDED_ON_GROUND
        lost = now_wall - last > fs.gcs_loss_timeout_s
        if not lost:
            if self._gcs_lost_wall is not None:
                self._gcs_lost_wall = None
                self.failsafe = None
                fl.events.append(Event(5, "GCS link regained"))
            return
        if self._gcs_lost_wall is None:
            self._gcs_lost_wall = now_wall
            if flying:
                self.failsafe = "gcs link lost"
                fl.hold()
                fl.events.append(Event(2, "Failsafe: GCS link lost: holding"))
            return
        if (
            flying
            and self.failsafe == "gcs link lost"
            and (now_wall - self._gcs_lost_wall > fs.action_delay_s)
        ):
            self.failsafe = "gcs link lost: acting"
            if fs.gcs_loss_action == 2:
                home = self.home.position_m[:2] if self.home is not None else (0.0, 0.0)
                fl.return_to_launch(home)
                fl.events.append(Event(2, "Failsafe: GCS link lost: returning"))
            elif fs.gcs_loss_action == 3:
                fl.land()
                fl.events.append(Event(2, "Failsafe: GCS link lost: landing"))

    def _check_fence(self, state: VehicleState) -> None:
        """Geofence (a cylinder about home and a ceiling, GF_MAX_HOR_DIST/GF_MAX_VER_DIST):
        on a breach, GF_ACTION; hold means stop and fly back just inside."""
        gf, fl = self.params.geofence, self.flight
        if gf.action == 0 or not fl.armed or fl.landed_state == LANDED_ON_GROUND:
            self._fence_breached = False
            return
        inside = self._inside_fence(state.position_m)
        if inside:
            if self._fence_breached:
                self._fence_breached = False
                self.failsafe = None
            return
        if self._fence_breached:
            return
        self._fence_breached = True
        self.failsafe = "geofence breach"
        fl.events.append(Event(2, "Geofence breached"))
        if gf.action == 1:
            return  # warn only
        if gf.action == 5:
            fl.land()
        elif gf.action == 3:
            home = self.home.position_m[:2] if self.home is not None else (0.0, 0.0)
            fl.return_to_launch(home)
        else:  # 2: hold, and return inside
            fl.goto(self._fence_clamp(state.position_m), None)

    def _fence_clamp(self, p: tuple[float, float, float]) -> tuple[float, float, float]:
        """The point 1 m inside the fence nearest to p."""
        gf = self.params.geofence
        home = self.home.position_m if self.home is not None else (0.0, 0.0, 0.0)
        dx, dy, z = p[0] - home[0], p[1] - home[1], p[2]
        r = math.hypot(dx, dy)
        if gf.max_hor_dist_m > 0 and r > gf.max_hor_dist_m - 1.0:
            k = max(0.0, gf.max_hor_dist_m - 1.0) / r
            dx, dy = dx * k, dy * k
        if gf.max_ver_dist_m > 0:
            z = min(z, home[2] + max(0.5, gf.max_ver_dist_m - 1.0))
        return (home[0] + dx, home[1] + dy, z)

    def _check_offboard(self, now_wall: float) -> None:
        fs = self.params.failsafe
        fl = self.flight
        if (
            fl.mode == "OFFBOARD"
            and fl.armed
            and self._last_setpoint_wall is not None
            and now_wall - self._last_setpoint_wall > fs.offboard_loss_timeout_s
        ):
            fl.hold()
            fl.events.append(Event(4, "Offboard stream lost: holding position"))
            self._offboard_lost_wall = now_wall
        if self._offboard_lost_wall is not None:
            if fl.mode != "AUTO.LOITER" or not fl.armed:
                self._offboard_lost_wall = None
            elif fs.offboard_loss_land_s > 0 and (
                now_wall - self._offboard_lost_wall > fs.offboard_loss_land_s
            ):
                self._offboard_lost_wall = None
                if fl.land()[0]:
                    fl.events.append(Event(4, "Offboard stream still lost: landing"))

    def _on_command(self, ep: GcsEndpoint, msg) -> None:
        if msg.target_system not in (0, self.sysid) or msg.target_component not in (
            0,
            ep.mav.srcComponent,
        ):
            return  # another vehicle's, or another component's of ours (a camera, a gimbal)
        self.counters.commands += 1
        cmd = int(msg.command)
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        if msg.get_type() == "COMMAND_INT":
            p += [msg.x, msg.y, msg.z]
            frame = int(msg.frame)
        else:
            p += [msg.param5, msg.param6, msg.param7]
            frame = -1
        # Command protocol: a retransmission (confirmation > 0) of a command we just executed
        # gets the same answer again, without running the command twice.
        key = (msg.get_srcSystem(), msg.get_srcComponent(), cmd)
        now = time.monotonic()
        if msg.get_type() == "COMMAND_LONG" and msg.confirmation > 0:
            prev = self._recent_commands.get(key)
            if prev is not None and prev[0] == p and now - prev[2] < 3.0:
                self.counters.duplicate_commands += 1
                ep.ack(msg, cmd, prev[1])
                return
        handler = self._handlers.get(cmd)
        if handler is None:
            ep.ack(msg, cmd, MAV_RESULT_UNSUPPORTED)
            self.counters.rejected_commands += 1
            return
        try:
            result, why = handler(ep, p, frame)
        except (ValueError, TypeError, OverflowError) as e:
            result, why = MAV_RESULT_FAILED, f"command {cmd} failed: {e}"
        self._recent_commands[key] = (p, result, now)
        ep.ack(msg, cmd, result)
        if result != MAV_RESULT_ACCEPTED:
            self.counters.rejected_commands += 1
            if why:
                ep.statustext(4, why)
                print(f"autopilot: {why}", flush=True)  # PX4's console says it too
        self._flush_events()

    @property
    def _handlers(self) -> dict[int, Callable[[GcsEndpoint, list[float], int], tuple[int, str]]]:
        return {
            mavlink2.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm,
            mavlink2.MAV_CMD_NAV_TAKEOFF: self._cmd_takeoff,
            mavlink2.MAV_CMD_NAV_LAND: self._cmd_land,
            mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH: self._cmd_rtl,
            mavlink2.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            mavlink2.MAV_CMD_DO_REPOSITION: self._cmd_reposition,
            mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_message_interval,
            mavlink2.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_capabilities,
            mavlink2.MAV_CMD_MISSION_START: self._cmd_mission_start,
            MAV_CMD_USER_1: self._cmd_trajectory,
        }

    @staticmethod
    def _result(ok_why: tuple[bool, str]) -> tuple[int, str]:
        ok, why = ok_why
        return (MAV_RESULT_ACCEPTED, "") if ok else (MAV_RESULT_DENIED, why)

    def _cmd_arm(self, ep: GcsEndpoint, p: list[float], frame: int) -> tuple[int, str]:
        force = math.isfinite(p[1]) and int(p[1]) == ARM_FORCE_MAGIC
        if p[0] == 1.0:
            h = self._health
            why_not = h.reason if h is not None else "no sensor data yet"
            ok, why = self.flight.arm(h is not None and h.valid, force, estimate_reason=why_not)
            if ok:
                self._set_home()
            return self._result((ok, why))
        if p[0] == 0.0:
            return self._result(self.flight.disarm(force=force))
        return MAV_RESULT_DENIED, f"Arm/disarm denied: param1 {p[0]} is neither 0 nor 1"

    def _cmd_takeoff(self, ep: GcsEndpoint, p: list[float], frame: int) -> tuple[int, str]:
        alt_amsl = p[6]
        # PX4: at least MIS_TAKEOFF_ALT above home (set at arming), or above here if no home.
        ground_z = self.home.position_m[2] if self.home else self.estimator.state().position_m[2]
        floor = ground_z + self.flight.params.takeoff_alt_m
        if math.isnan(alt_amsl):  # MAVLink: NaN is "the default"; infinity is never meant
            return self._result(self.flight.takeoff(floor))
        if math.isinf(alt_amsl):
            return MAV_RESULT_DENIED, f"Takeoff denied: altitude {alt_amsl} m"
        origin = self.estimator.origin
        if origin is None:
            return MAV_RESULT_TEMPORARILY_REJECTED, "Takeoff denied: no home altitude yet"
        z = alt_amsl - origin.alt_m
        if z > floor + 500.0:
            return MAV_RESULT_DENIED, f"Takeoff denied: altitude {alt_amsl:.1f} m AMSL absurd"
        if z < floor:
            self.flight.events.append(Event(6, f"Using minimum takeoff altitude: {floor:.2f} m"))
            z = floor
        return self._result(self.flight.takeoff(z))

    def _cmd_land(self, ep: GcsEndpoint, p: list[float], frame: int) -> tuple[int, str]:
        return self._result(self.flight.land())

    def _cmd_rtl(self, ep: GcsEndpoint, p: list[float], frame: int) -> tuple[int, str]:
        if not self.flight.armed or self.flight.landed_state == LANDED_ON_GROUND:
            return MAV_RESULT_DENIED, "RTL denied: not flying"
        home = self.home.position_m[:2] if self.home is not None else (0.0, 0.0)
        self.flight.return_to_launch(home)
        return MAV_RESULT_ACCEPTED, ""

    def _cmd_set_mode(self, ep: GcsEndpoint, p: list[float], frame: int) -> tuple[int, str]:
        if not (math.isfinite(p[0]) and int(p[0]) & px4modes.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
            return MAV_RESULT_DENIED, "Mode denied: only custom (PX4) modes are supported"
        mode = px4modes.from_set_mode(p[1], p[2]) if math.isfinite(p[1] + p[2]) else None
        if mode is None:
            return MAV_RESULT_DENIED, f"Mode denied: unknown mode {p[1]:g}/{p[2]:g}"
        if mode.name == "AUTO.RTL":
            return self._cmd_rtl(ep, p, frame)
        return self._result(
            self.flight.set_mode(
                mode.name, offboard_ready=self.offboard_alive(), mission=self._mission_factory()
            )
        )

    def _cmd_reposition(self, ep: GcsEndpoint, p: list[float], frame: int) -> tuple[int, str]:
        origin = self.estimator.origin
        if origin is None:
            return MAV_RESULT_TEMPORARILY_REJECTED, "Reposition denied: no position yet"
        if frame >= 0:  # COMMAND_INT: x, y are lat/lon in degE7 for every global frame
            if frame not in GLOBAL_FRAMES:
                return MAV_RESULT_DENIED, f"Reposition denied: frame {frame} is not global"
            lat, lon = p[4] * 1e-7, p[5] * 1e-7
        else:  # COMMAND_LONG: degrees as floats
            lat, lon = p[4], p[5]
        alt = p[6]
        if not all(math.isfinite(v) for v in (lat, lon, alt)) or abs(lat) > 90 or abs(lon) > 180:
            return MAV_RESULT_DENIED, "Reposition denied: invalid position"
        if frame in RELATIVE_ALT_FRAMES:
            alt += self.home.alt_m if self.home is not None else origin.alt_m
        n, e, d = origin.geodetic_to_ned(lat, lon, alt)
        target = frames.ned_to_enu((n, e, d))
        if not self._inside_fence(target):
            return MAV_RESULT_DENIED, "Reposition denied: outside the geofence"
        ground_z = self.home.position_m[2] if self.home is not None else 0.0
        if target[2] - ground_z < self.params.mission.min_alt_m:
            return MAV_RESULT_DENIED, (
                f"Reposition denied: {target[2] - ground_z:.1f} m above home"
                f" < {self.params.mission.min_alt_m:g} m"
            )
        if math.isinf(p[3]):
            return MAV_RESULT_DENIED, f"Reposition denied: yaw {p[3]}"
        yaw = None
        if math.isfinite(p[3]):
            yaw = frames.euler_ned_to_internal((0.0, 0.0, p[3]))[2]  # param4: yaw, rad (PX4)
        return self._result(self.flight.goto(target, yaw))

    def _cmd_message_interval(self, ep: GcsEndpoint, p: list[float], frame: int) -> tuple[int, str]:
        if not (math.isfinite(p[0]) and math.isfinite(p[1])):
            return MAV_RESULT_DENIED, "Message interval denied: non-finite"
        why = interval_problem(p[1])
        if why:
            return MAV_RESULT_DENIED, f"Message interval denied: {why}"
        if ep.set_interval(int(p[0]), p[1]):
            return MAV_RESULT_ACCEPTED, ""
        return MAV_RESULT_DENIED, f"Message interval denied: message {int(p[0])} not streamed"

    def _cmd_request_message(self, ep: GcsEndpoint, p: list[float], frame: int) -> tuple[int, str]:
        if not math.isfinite(p[0]):
            return MAV_RESULT_DENIED, f"Request denied: message id {p[0]}"
        if any(sv.request(ep, int(p[0]), self.time_boot_ms()) for sv in self.services):
            return MAV_RESULT_ACCEPTED, ""
        if ep.request(int(p[0]), self.snapshot()):
            return MAV_RESULT_ACCEPTED, ""
        return MAV_RESULT_DENIED, f"Request denied: message {int(p[0])} not available"

    def _cmd_capabilities(self, ep: GcsEndpoint, p: list[float], frame: int) -> tuple[int, str]:
        ep.request(streams.MSG_IDS["AUTOPILOT_VERSION"], self.snapshot())
        return MAV_RESULT_ACCEPTED, ""

    def _cmd_mission_start(self, ep: GcsEndpoint, p: list[float], frame: int) -> tuple[int, str]:
        return self._result(self.flight.set_mode("AUTO.MISSION", mission=self._mission_factory()))

    # --- missions -------------------------------------------------------------------------
    def _mission_factory(self) -> Callable[[], Any] | None:
        """Builds the uploaded mission's trajectory from where the reference is now."""
        if self.mission is None or self.mission.plan is None or not self.mission.count:
            return None
        plan = self.mission.plan

        def build() -> tuple[Any, bool]:
            ref = self.flight.reference
            run = mission_trajectory(plan, ref.position_m, self.params, ref.yaw_rad)
            self._mission_run, self._mission_t = run, 0.0
            self.mission.active = True
            self.mission.set_current(0, self.gcs)
            return run.trajectory, run.land_seq is not None

        return build

    def _on_landed(self) -> None:
        """Touchdown: a mission ending in NAV_LAND has reached its last item (as PX4)."""
        run, ms = self._mission_run, self.mission
        if run is not None and ms is not None and ms.active and run.land_seq is not None:
            ms.item_reached(run.land_seq, self.gcs)
        if ms is not None:
            ms.active = False
        self._mission_run = None

    def _on_mission_progress(self, t_traj: float) -> None:
        run = self._mission_run
        if run is None or self.mission is None:
            return
        for seq in run.reached_between(self._mission_t, t_traj):
            self.mission.item_reached(seq, self.gcs)
        self._mission_t = t_traj

    def _cmd_trajectory(self, ep: GcsEndpoint, p: list[float], frame: int) -> tuple[int, str]:
        """MAV_CMD_USER_1: fly an onboard library trajectory (docs/wire-contract.md)."""
        try:
            name, kw = trajectory_request(p)
        except ValueError as e:
            return MAV_RESULT_DENIED, f"Trajectory denied: {e}"
        origin = tuple(p[4:7])
        if any(math.isinf(v) for v in origin):  # NaN: start where the reference is
            return MAV_RESULT_DENIED, f"Trajectory denied: origin {origin}"

        def check(traj: Any) -> str | None:
            return trajectory_problem(traj, self._inside_fence)

        return self._result(
            self.flight.start_trajectory(name, origin_enu=_neu_to_enu(origin), check=check, **kw)
        )

    # --- home, fence ----------------------------------------------------------------------
    def _set_home(self) -> None:
        origin = self.estimator.origin
        st = self.estimator.state()
        if origin is None:
            return
        n, e, d = frames.enu_to_ned(st.position_m)
        lat, lon, alt = origin.ned_to_geodetic(n, e, d)
        self.home = streams.Home(st.position_m, st.euler_rad[2], lat, lon, alt)

    def _inside_fence(self, p_enu: tuple[float, float, float]) -> bool:
        gf = self.params.geofence
        home = self.home.position_m if self.home is not None else (0.0, 0.0, 0.0)
        if gf.max_hor_dist_m > 0 and math.dist(p_enu[:2], home[:2]) > gf.max_hor_dist_m:
            return False
        return not (gf.max_ver_dist_m > 0 and p_enu[2] - home[2] > gf.max_ver_dist_m)

    def _statustext(self, severity: int, text: str) -> None:
        for g in self.gcs:
            g.statustext(severity, text)

    def _flush_events(self) -> None:
        ev = self.flight.events
        while ev:
            e = ev.pop(0)
            self._statustext(e.severity, e.text)


# MAV_CMD_USER_1 param1 -> library name; param2/3/4 -> its size/rate/duration keywords.
TRAJECTORY_IDS = {0: "paper", 1: "circle", 2: "helix", 3: "figure8", 4: "hover"}
_TRAJ_KW = {
    "paper": (None, None, "duration_s"),
    "circle": ("radius_m", "omega_radps", "duration_s"),
    "helix": ("radius_m", "omega_radps", "duration_s"),
    "figure8": ("a_m", "omega_radps", "duration_s"),
    "hover": (None, None, "duration_s"),
}


def trajectory_request(p: list[float]) -> tuple[str, dict[str, float]]:
    """(library name, keyword arguments) of a MAV_CMD_USER_1; ValueError when malformed."""
    if not math.isfinite(p[0]) or int(p[0]) not in TRAJECTORY_IDS or p[0] != int(p[0]):
        raise ValueError(f"unknown trajectory id {p[0]:g} (known: {TRAJECTORY_IDS})")
    name = TRAJECTORY_IDS[int(p[0])]
    kw: dict[str, float] = {}
    for key, value in zip(_TRAJ_KW[name], p[1:4], strict=True):
        if math.isnan(value):
            continue  # NaN: the library default
        if key is None:
            continue
        if not math.isfinite(value) or value <= 0:
            raise ValueError(f"{key} must be a positive number, got {value:g}")
        kw[key] = float(value)
    if name == "figure8" and "a_m" in kw:
        kw["b_m"] = kw["a_m"]
    # The command's origin (params 5-7) is the shape's centre: no built-in offset.
    if name in ("circle", "helix", "figure8"):
        kw["center_m"] = (0.0, 0.0, 0.0)
    elif name == "hover":
        kw["position_m"] = (0.0, 0.0, 0.0)
    if kw.get("duration_s", 0.0) > 3600.0:
        raise ValueError("duration_s above one hour")
    return name, kw


# SET_MESSAGE_INTERVAL: the fastest stream asked for (the QS_SR_*_HZ parameters' limit).
MAX_STREAM_HZ = 500.0
# MAV_CMD_USER_1: the trajectory is checked at this many evenly spaced times before it flies,
# against the geofence and the offboard setpoint bounds (absurd, not merely fast). It runs in
# the loop thread: ~3 us a sample, so 200 keep the stall under one 500 Hz period (1 000 cost
# ~5 ms: deadline misses in the soak). Between samples the in-flight geofence still holds.
TRAJ_CHECK_SAMPLES = 200
TRAJ_MAX_SPEED_MPS = offboard.MAX_ABS_VELOCITY_MPS
TRAJ_MAX_ACCEL_MPS2 = offboard.MAX_ABS_ACCEL_MPS2


def interval_problem(interval_us: float) -> str | None:
    """Why a SET_MESSAGE_INTERVAL interval (us; -1 off, 0 default) is refused, or None."""
    if not math.isfinite(interval_us):
        return f"interval {interval_us} us"
    if interval_us < 0 and interval_us != -1:
        return f"{interval_us:g} us (-1 off, 0 default)"
    if 0 < interval_us < 1e6 / MAX_STREAM_HZ:
        return f"faster than {MAX_STREAM_HZ:g} Hz: {interval_us:g} us"
    return None


def trajectory_problem(
    traj: Any,
    inside: Callable[[tuple[float, float, float]], bool],
    samples: int = TRAJ_CHECK_SAMPLES,
) -> str | None:
    """Why a trajectory (local ENU) must not be flown, or None: a sample not finite, outside
    the fence (`inside`), or faster / harder than the offboard bounds. Sampled evenly over its
    first hour, and at its end (where a long blend to a far origin arrives)."""
    d = traj.duration_s
    if math.isnan(d) or d < 0:
        return f"duration {d}"
    horizon = min(d, 3600.0)
    times = [horizon * k / samples for k in range(samples + 1)]
    for t in times + ([d] if math.isfinite(d) and d > horizon else []):
        r = traj.sample(t)
        if not all(math.isfinite(v) for v in (*r.position_m, *r.velocity_mps, *r.accel_mps2)):
            return f"not finite at t = {t:.1f} s"
        speed, accel = math.hypot(*r.velocity_mps), math.hypot(*r.accel_mps2)
        if speed > TRAJ_MAX_SPEED_MPS:
            return f"{speed:.3g} m/s > {TRAJ_MAX_SPEED_MPS:g} m/s at t = {t:.1f} s"
        if accel > TRAJ_MAX_ACCEL_MPS2:
            return f"{accel:.3g} m/s^2 > {TRAJ_MAX_ACCEL_MPS2:g} at t = {t:.1f} s"
        if not inside(r.position_m):
            return f"leaves the geofence at t = {t:.1f} s"
    return None


def _neu_to_enu(neu: tuple[float, ...]) -> tuple[float, float, float]:
    """(north, east, up) with NaN kept -> ENU, NaN kept: the 'use current position' marker."""
    return (float(neu[1]), float(neu[0]), float(neu[2]))
