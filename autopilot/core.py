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

from autopilot import telemetry_schema as schema
from autopilot.flight.logic import LANDED_IN_AIR, Event, FlightLogic
from autopilot.mavlink import plant_codec
from autopilot.mavlink.gcs import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_UNSUPPORTED,
    GcsEndpoint,
    Identity,
)
from autopilot.mavlink.link import Link
from autopilot.params import AutopilotParams
from autopilot.types import ControlOutput, Inputs, VehicleState

MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_COMPONENT_ARM_DISARM = 400
ARM_FORCE_MAGIC = 21196
HIL_SENSOR_RESET = 1 << 31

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
    _t_s: float = 0.0
    _last_sensor_usec: int = -1
    _next_tick_s: float = 0.0
    _last_sensor_wall: float | None = None
    _u_applied: Inputs = ZERO_U
    _motors_on: bool = False
    _last_out: ControlOutput | None = None
    _boot_wall: float = field(default_factory=time.monotonic)
    _autostarted: bool = False
    _plant_heard: bool = False
    _next_plant_hb: float = 0.0
    _stop: bool = False
    _truth_seen: bool = False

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
        while not self._stop:
            now = time.monotonic()
            if end is not None and now >= end:
                break
            self._housekeeping(now)
            try:
                ready, _, _ = select.select(fds, [], [], 0.02)
            except InterruptedError:
                continue
            for fd in ready:
                link = by_fd[fd]
                for msg in link.recv_all():
                    if link is self.plant:
                        self.on_plant_message(msg)
                    else:
                        self.on_gcs_message(self._endpoint(link), msg)

    def _endpoint(self, link: Link) -> GcsEndpoint:
        for g in self.gcs:
            if g.link is link:
                return g
        raise KeyError(link.name)

    def _housekeeping(self, now_wall: float) -> None:
        # Until the plant has answered, tell it where we are (it learns our address from it).
        if not self._plant_heard and now_wall >= self._next_plant_hb:
            self.plant.mav.heartbeat_send(2, 12, 0, 0, 3)
            self._next_plant_hb = now_wall + 0.5
        if not self.lockstep:
            self._t_s = now_wall - self._boot_wall
        ident = self.identity()
        state = self.estimator.state()
        for g in self.gcs:
            g.streams(now_wall, self.time_boot_ms(), ident, state)
        self._flush_events()
        timeout = self.params.loop.sensor_timeout_s
        if (
            self._last_sensor_wall is not None
            and now_wall - self._last_sensor_wall > max(timeout, 1.0 if self.lockstep else timeout)
            and self.flight.armed
        ):
            self.flight.failsafe_land("sensor stream lost")

    def identity(self) -> Identity:
        return Identity(armed=self.flight.armed, mode=self.flight.mode)

    # --- plant side -----------------------------------------------------------------------
    def on_plant_message(self, msg) -> None:
        self._plant_heard = True
        kind = msg.get_type()
        if kind == "HIL_SENSOR":
            self._on_sensor(msg)
        elif kind == "HIL_GPS":
            self.estimator.on_gps(plant_codec.gps_from_hil_gps(msg))
        elif kind == "HIL_STATE_QUATERNION":
            m = plant_codec.state_from_hil_state_quaternion(msg)
            self.estimator.on_state_quaternion(m)
            if self.truth is None and self.truth_factory is not None:
                origin = self.estimator.origin
                if origin is not None:
                    self.truth = self.truth_factory(origin)
            if self.truth is not None:
                self.truth.on_state_quaternion(m)
                self._truth_seen = True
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
        self._last_sensor_usec = usec
        self._last_sensor_wall = time.monotonic()
        self.counters.sensors += 1
        if self.lockstep:
            self._t_s = usec * 1e-6
        t_est0 = time.perf_counter()
        self.estimator.on_imu(plant_codec.imu_from_hil_sensor(msg))
        est_us = (time.perf_counter() - t_est0) * 1e6
        t = usec * 1e-6
        if t + 1e-9 >= self._next_tick_s:
            self._control_tick(t, est_us, t_rx)
            self._next_tick_s = max(self._next_tick_s + self.period_s, t + 0.5 * self.period_s)
        self._send_controls(usec)
        if self.timing is not None:
            self.timing.add("sensor_to_actuator_us", (time.perf_counter() - t_rx) * 1e6)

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

    def _control_tick(self, t: float, est_us: float, t_rx: float) -> None:
        self.counters.control_ticks += 1
        if self.timing is not None:
            self.timing.add("estimator_us", est_us)
            self.timing.tick(t if self.lockstep else t_rx)
        state: VehicleState = self.estimator.state()
        health = self.estimator.health()
        if not health.valid and self.flight.armed:
            self.flight.failsafe_land(f"estimator: {health.reason}")
        self._maybe_autostart(health.valid)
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
        failsafe = None if health.valid else health.reason
        tm.publish(
            "status",
            t,
            schema.status_payload(
                self.flight.armed, self.flight.mode, failsafe, health.valid, self.lockstep
            ),
        )

    def _truth(self) -> VehicleState | None:
        return None if self.truth is None or not self._truth_seen else self.truth.state()

    def close(self) -> None:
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
        ok, why = self.flight.start_trajectory(name, absolute=True)
        if not ok:
            self.flight.events.append(Event(3, f"Autostart failed: {why}"))

    def _send_controls(self, usec: int) -> None:
        controls, mode, flags = plant_codec.actuator_fields(
            self._u_applied, self.flight.armed and self._motors_on, self.lockstep
        )
        self.plant.mav.hil_actuator_controls_send(usec, controls, mode, flags)

    # --- ground-station side --------------------------------------------------------------
    def on_gcs_message(self, ep: GcsEndpoint, msg) -> None:
        kind = msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._on_command(ep, msg)

    def _on_command(self, ep: GcsEndpoint, msg) -> None:
        sysid = self.plant.mav.srcSystem
        if msg.target_system not in (0, sysid):
            return
        self.counters.commands += 1
        cmd = int(msg.command)
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        if msg.get_type() == "COMMAND_INT":
            p += [msg.x, msg.y, msg.z]
        else:
            p += [msg.param5, msg.param6, msg.param7]
        handler = {
            MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm,
            MAV_CMD_NAV_TAKEOFF: self._cmd_takeoff,
            MAV_CMD_NAV_LAND: self._cmd_land,
        }.get(cmd)
        if handler is None:
            ep.ack(msg, cmd, MAV_RESULT_UNSUPPORTED)
            self.counters.rejected_commands += 1
            return
        try:
            ok, why = handler(p)
        except (ValueError, TypeError) as e:
            ok, why = False, f"command {cmd} failed: {e}"
            ep.ack(msg, cmd, MAV_RESULT_FAILED)
            self._statustext(3, why)
            return
        ep.ack(msg, cmd, MAV_RESULT_ACCEPTED if ok else MAV_RESULT_DENIED)
        if not ok:
            self.counters.rejected_commands += 1
            self._statustext(4, why)
        self._flush_events()

    def _cmd_arm(self, p: list[float]) -> tuple[bool, str]:
        force = int(p[1]) == ARM_FORCE_MAGIC if math.isfinite(p[1]) else False
        if p[0] == 1.0:
            return self.flight.arm(self.estimator.health().valid, force=force)
        if p[0] == 0.0:
            return self.flight.disarm(force=force)
        return False, f"Arm/disarm denied: param1 {p[0]} is neither 0 nor 1"

    def _cmd_takeoff(self, p: list[float]) -> tuple[bool, str]:
        alt_amsl = p[6]
        origin = getattr(self.estimator, "origin", None)
        ground_z = self.estimator.state().position_m[2]
        floor = ground_z + self.flight.params.takeoff_alt_m
        if alt_amsl is None or not math.isfinite(alt_amsl):
            return self.flight.takeoff(floor)
        if origin is None:
            return False, "Takeoff denied: no home altitude yet"
        z = alt_amsl - origin.alt_m
        if z < floor:
            self.flight.events.append(Event(6, f"Using minimum takeoff altitude: {floor:.2f} m"))
            z = floor
        return self.flight.takeoff(z)

    def _cmd_land(self, p: list[float]) -> tuple[bool, str]:
        return self.flight.land()

    def _statustext(self, severity: int, text: str) -> None:
        for g in self.gcs:
            g.statustext(severity, text)

    def _flush_events(self) -> None:
        ev = self.flight.events
        while ev:
            e = ev.pop(0)
            self._statustext(e.severity, e.text)
