"""The flight state machine: arming, takeoff, hold, land, trajectories, failsafe descent.

Pure logic: it never touches a socket or a clock. The loop calls `update()` once per control
tick with the autopilot clock (simulation time in lockstep) and the estimate; commands from the
links call `arm()`, `takeoff()`, ... and get `(accepted, reason)` back for their COMMAND_ACK.

Modes follow PX4's names (quadsil.px4modes). Landed state follows MAV_LANDED_STATE.

Over 400 lines: one state machine whose modes share the reference, the segment and the landed
state; its pure parts live beside it (governor.py, offboard.py, preflight.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

from autopilot.flight.governor import Limits, Segment
from autopilot.flight.offboard import OffboardFollower, OffboardSetpoint
from autopilot.flight.preflight import arming_refusal
from autopilot.params import FlightParams
from autopilot.trajectory.blend import BlendedStart
from autopilot.types import Reference, VehicleState
from quadsil import mav

# MAV_LANDED_STATE
LANDED_UNDEFINED = mav.LANDED_UNDEFINED
LANDED_ON_GROUND = mav.LANDED_ON_GROUND
LANDED_IN_AIR = mav.LANDED_IN_AIR
LANDED_TAKEOFF = mav.LANDED_TAKEOFF
LANDED_LANDING = mav.LANDED_LANDING


class TrajectoryLike(Protocol):
    duration_s: float

    def sample(self, t_s: float) -> Reference: ...


TOUCHDOWN_NONE, TOUCHDOWN_MAYBE, TOUCHDOWN_LANDED = 0, 1, 2
# Ground contact (still and low thrust) for this long = "maybe landed": motors to idle at once.
# The plant's ground holds the vehicle (rates zero), so every moment the attitude loop sends
# after contact pushes against the ground and its observers read the missing response as a
# disturbance: at half of land_detect_time_s (0.5 s) they had wound the moments into their
# 8 N m limit for ~half the steps to disarm. 20 ms filters a single-sample "still".
GROUND_CONTACT_S = 0.02
# Held up: thrust below land_detect_thrust_frac m g accelerates a free vehicle down at
# (1 - frac) g or more; on the ground its descent only slows. So low thrust with the (low-passed)
# vertical acceleration above half of that is contact too, before the estimate is "still": the
# estimate's descent speed decays over ~0.3 s after an inelastic touchdown, and meanwhile
# the attitude loop chased the tilt a thrust vector near zero asks for into its limits.
VZ_RATE_TAU_S = 0.05  # low-pass of d(vz)/dt: 1 cm/s quantisation (truth) -> 0.2 m/s^2
# Impact: the estimate's vertical acceleration above what the thrust can give (u1/m - g) by
# this much is the ground pushing back, at once (PX4's "hit ground": descending commanded,
# not descending). It must not wait for the thrust to drop: the velocity loop cuts the thrust
# as the descent stops, and with it the thrust vector's vertical part, so the tilt it asks for
# (and the command filter's derivatives of it) drove the moments into their 8 N m limit within
# 30 ms of touchdown. The margin: the light wind's 0.2 + 0.2 m/s^2 gusts, a few % of mass
# error (0.3 m/s^2) and the low-passed 1 cm/s quantisation of truth (0.2 m/s^2), with room.
IMPACT_MARGIN_MPS2 = 1.5
# Taking off: within this of home's height (and still) the vehicle is still on the ground: the
# estimate's vertical wander at rest is ~1-2 cm.
TAKEOFF_CLEAR_M = 0.05


@dataclass
class FlightOutput:
    """What the loop needs from the flight logic for one control tick."""

    motors_on: bool  # False: send zero controls (disarmed, or armed and idling on the ground)
    reference: Reference
    reset_controller: bool  # integrators must not wind up against the ground
    mode: str
    landed_state: int


@dataclass
class Event:
    severity: int  # MAV_SEVERITY
    text: str


@dataclass
class FlightLogic:
    params: FlightParams
    hover_thrust_n: float  # m g of the nominal vehicle: landing detection compares against it
    make_trajectory: Callable[..., TrajectoryLike] | None = None
    armed: bool = False
    mode: str = "AUTO.LOITER"
    landed_state: int = LANDED_ON_GROUND
    events: list[Event] = field(default_factory=list)
    _ref: Reference = field(default_factory=Reference)
    _segment: Segment | None = None
    _segment_t0: float = 0.0
    _traj: TrajectoryLike | None = None
    _traj_t0: float = 0.0
    _traj_name: str = ""
    _land_since: float | None = None
    _vz_prev: tuple[float, float] | None = None  # (t, vz) of the last tick, for d(vz)/dt
    _vz_rate: float = 0.0  # low-passed d(vz)/dt of the estimate, m/s^2 (up positive)
    _t: float = 0.0
    _state: VehicleState = field(default_factory=VehicleState)
    _was_idle: bool = True
    _u1_last: float = 0.0
    _offboard: OffboardFollower | None = None
    _setpoint: OffboardSetpoint | None = None
    _rtl_home: tuple[float, float] | None = None
    _rtl_climbing: bool = False
    _ground_z: float = 0.0  # local z (m, up) at arming: home's ground height
    _pending_takeoff: bool = False
    mission_progress: Callable[[float], None] | None = None  # called with the trajectory time
    _mission_land: bool = False
    on_landed: Callable[[], None] | None = None  # called once at touchdown (landing detected)
    _traj_done: bool = False

    @property
    def reference(self) -> Reference:
        """The reference of the last tick (where a new trajectory must start)."""
        return self._ref

    @property
    def limits(self) -> Limits:
        p = self.params
        return Limits(
            speed_xy_mps=p.max_speed_xy_mps,
            speed_up_mps=p.max_speed_up_mps,
            speed_down_mps=p.max_speed_down_mps,
            accel_xy_mps2=p.max_accel_xy_mps2,
            accel_up_mps2=p.max_accel_up_mps2,
            accel_down_mps2=p.max_accel_xy_mps2,
        )

    # --- commands ------------------------------------------------------------------------
    def arm(
        self, estimate_ok: bool, force: bool = False, estimate_reason: str = ""
    ) -> tuple[bool, str]:
        """Arm, or (False, PX4's "Preflight Fail: ..." sentence) from the pre-arm checks
        (flight.preflight); `estimate_reason`: the estimator's health reason."""
        if self.armed:
            return True, "already armed"
        why = arming_refusal(
            estimate_ok, estimate_reason, self.landed_state == LANDED_ON_GROUND, force
        )
        if why is not None:
            return False, why
        self.armed = True
        self._ground_z = self._state.position_m[2]  # home's height: RTL climbs above it
        self._hold_here()
        self._emit(mav.SEV_INFO, "Armed")
        if self.mode == "AUTO.TAKEOFF" or self._pending_takeoff:
            self._pending_takeoff = False
            self.takeoff(None)
        return True, ""

    def disarm(self, force: bool = False) -> tuple[bool, str]:
        if not self.armed:
            return True, "already disarmed"
        if not force and self.landed_state not in (LANDED_ON_GROUND, LANDED_UNDEFINED):
            return False, "Disarming denied: not landed"
        self.armed = False
        self._traj = None
        self._segment = None
        self._emit(mav.SEV_INFO, "Disarmed")
        return True, ""

    def takeoff(self, alt_rel_m: float | None = None) -> tuple[bool, str]:
        """Climb to alt_rel_m above home (local z = 0) over the current x, y (None:
        takeoff_alt_m)."""
        if not self.armed:
            return False, "Takeoff denied: disarmed"
        alt = self.params.takeoff_alt_m if alt_rel_m is None else alt_rel_m
        if not math.isfinite(alt) or alt <= 0.0 or alt > 500.0:
            return False, f"Takeoff denied: altitude {alt} m out of range"
        p = self._state.position_m
        base = self._ref if self.landed_state == LANDED_IN_AIR else self._rest_here()
        if self.landed_state != LANDED_ON_GROUND and alt < p[2]:
            # PX4 (navigator takeoff): a takeoff never goes down; hold the current altitude.
            alt = p[2]
            self._emit(mav.SEV_NOTICE, "Already higher than takeoff altitude")
        target = (p[0], p[1], alt)
        self._start_segment(base, target, base.yaw_rad)
        self.mode = "AUTO.TAKEOFF"
        if self.landed_state == LANDED_ON_GROUND:
            self.landed_state = LANDED_TAKEOFF
        self._emit(mav.SEV_INFO, f"Takeoff to {alt:.1f} m")
        return True, ""

    def land(self) -> tuple[bool, str]:
        if not self.armed or self.landed_state == LANDED_ON_GROUND:
            return False, "Land denied: not flying"
        self.mode = "AUTO.LAND"
        self._traj, self._offboard, self._segment = None, None, None
        self._land_ref = self._ref
        self._land_t0 = self._t
        self._land_since = None
        self.landed_state = LANDED_LANDING
        self._emit(mav.SEV_INFO, "Landing")
        return True, ""

    def hold(self) -> tuple[bool, str]:
        self.mode = "AUTO.LOITER"
        self._traj_done = False
        self._traj, self._offboard = None, None
        if self.armed and self.landed_state != LANDED_ON_GROUND:
            self._brake()
        return True, ""

    def goto(self, target_m: tuple[float, float, float], yaw_rad: float | None) -> tuple[bool, str]:
        if not self.armed or self.landed_state == LANDED_ON_GROUND:
            return False, "Reposition denied: not flying"
        if not all(math.isfinite(v) for v in target_m) or (
            yaw_rad is not None and not math.isfinite(yaw_rad)
        ):
            return False, "Reposition denied: non-finite target"
        self.mode = "AUTO.LOITER"
        self._traj, self._offboard, self._traj_done = None, None, False
        self._start_segment(self._ref, target_m, self._ref.yaw_rad if yaw_rad is None else yaw_rad)
        return True, ""

    def start_trajectory(
        self,
        name: str,
        absolute: bool = False,
        origin_enu: tuple[float, float, float] | None = None,
        check: Callable[[TrajectoryLike], str | None] | None = None,
        **kw: Any,
    ) -> tuple[bool, str]:
        """Fly a library trajectory.

        absolute=True flies its coordinates and its clock as given (experiments: the paper's run,
        whose reference is xi_d(t) of the plant's time t).
        Otherwise its coordinates are offsets from `origin_enu` (m, local ENU); a NaN or missing
        component is chosen so the trajectory starts where the reference is now, and the
        library's blend removes any remaining jump in velocity, acceleration and yaw.
        `check(trajectory)` says why the built trajectory must not be flown (None: fly it)."""
        if self.make_trajectory is None:
            return False, "Trajectory denied: no trajectory library"
        if not self.armed or (self.landed_state == LANDED_ON_GROUND and not absolute):
            return False, "Trajectory denied: not flying"
        try:
            traj: Any = self.make_trajectory(name, **kw)
            if not absolute:
                r0 = traj.sample(0.0).position_m
                o = origin_enu or (math.nan, math.nan, math.nan)
                here = self._ref.position_m
                shift = tuple(o[i] if math.isfinite(o[i]) else here[i] - r0[i] for i in range(3))
                shifted = Shifted(traj, shift)  # type: ignore[arg-type]
                gap = math.dist(shifted.sample(0.0).position_m, here)
                traj = BlendedStart(shifted, self._ref, self._blend_time(gap))
        except (KeyError, ValueError, TypeError) as e:
            return False, f"Trajectory denied: {e}"
        why = check(traj) if check is not None else None
        if why:
            return False, f"Trajectory denied: {why}"
        # Absolute: its own time too (t = 0 at the plant's t = 0), as the paper's reference.
        t0 = 0.0 if absolute else self._t
        self._traj, self._traj_t0, self._traj_name = traj, t0, name
        self._traj_done = False
        self._segment, self._offboard = None, None
        self.mode = "AUTO.TRAJECTORY"
        if self.landed_state == LANDED_ON_GROUND:
            self.landed_state = LANDED_IN_AIR
        self._emit(mav.SEV_INFO, f"Trajectory {name} started")
        return True, ""

    def trajectory_progress(self) -> float | None:
        """Fraction of the active trajectory flown; 1.0 in the hold that follows its end (so
        a client sees it finish); None otherwise."""
        if self._traj is None:
            return 1.0 if self._traj_done and self.mode == "AUTO.LOITER" else None
        d = self._traj.duration_s
        return 1.0 if d <= 0 or not math.isfinite(d) else min(1.0, (self._t - self._traj_t0) / d)

    def failsafe_land(self, reason: str) -> None:
        """Controlled descent (or motors off on the ground): the estimate cannot be trusted."""
        if not self.armed:
            return
        if self.landed_state == LANDED_ON_GROUND:
            self.disarm(force=True)
            self._emit(mav.SEV_CRITICAL, f"Failsafe: {reason}: disarmed")
            return
        if self.mode != "AUTO.LAND":
            self.land()
            self._emit(mav.SEV_CRITICAL, f"Failsafe: {reason}: landing")

    def set_mode(
        self, name: str, offboard_ready: bool = False, mission: Callable[[], Any] | None = None
    ) -> tuple[bool, str]:
        """MAV_CMD_DO_SET_MODE with PX4's semantics; `offboard_ready`: a setpoint stream is
        alive; `mission`: builds the mission's trajectory (None: no mission loaded)."""
        flying = self.armed and self.landed_state != LANDED_ON_GROUND
        if name in ("AUTO.LOITER", "POSCTL"):
            self.hold()
            self.mode = name
            return True, ""
        if name == "AUTO.TAKEOFF":
            if not self.armed:
                self.mode, self._pending_takeoff = name, True
                return True, ""
            return self.takeoff(None)
        if name == "AUTO.LAND":
            if not flying:
                return False, "Land denied: not flying"
            return self.land()
        if name == "OFFBOARD":
            if not offboard_ready:
                return False, "Offboard denied: no setpoint stream (>= 2 Hz)"
            self._traj, self._segment = None, None
            self._offboard = OffboardFollower(self._ref, self.limits)
            self.mode = name
            if self.armed and self.landed_state == LANDED_ON_GROUND:
                self.landed_state = LANDED_TAKEOFF
            return True, ""
        if name == "AUTO.MISSION":
            if mission is None:
                return False, "Mission denied: no mission uploaded"
            if not self.armed:
                return False, "Mission denied: disarmed"
            try:
                traj, self._mission_land = mission()
            except (ValueError, TypeError) as e:
                return False, f"Mission denied: {e}"
            self._traj, self._traj_t0, self._traj_name = traj, self._t, "mission"
            self._segment = None
            self.mode = name
            if self.landed_state == LANDED_ON_GROUND:
                self.landed_state = LANDED_TAKEOFF
            self._emit(mav.SEV_INFO, "Mission started")
            return True, ""
        if name == "AUTO.RTL":
            if not flying:
                return False, "RTL denied: not flying"
            self.return_to_launch()
            return True, ""
        if name == "AUTO.TRAJECTORY":
            if self._traj is None or self.mode != "AUTO.TRAJECTORY":
                return False, "Trajectory mode: start one with MAV_CMD_USER_1"
            return True, ""
        return False, f"Mode {name} not supported (no manual control)"

    def offboard_setpoint(self, sp: OffboardSetpoint) -> None:
        self._setpoint = sp

    def return_to_launch(self, home_xy: tuple[float, float] = (0.0, 0.0)) -> None:
        """PX4's return: climb over here to RTL_RETURN_ALT above home (the ground height at
        arming) unless already higher, fly to home at that altitude, then land."""
        self.mode = "AUTO.RTL"
        self._traj, self._offboard = None, None
        z_now = max(self._ref.position_m[2], self._state.position_m[2])
        z = max(z_now, self._ground_z + self.params.rtl_return_alt_m)
        self._rtl_home = home_xy
        here = self._ref.position_m
        self._rtl_climbing = z > z_now
        if self._rtl_climbing:
            self._start_segment(self._ref, (here[0], here[1], z), self._ref.yaw_rad)
            climb_m = z - self._ground_z
            self._emit(mav.SEV_NOTICE, f"Returning to launch: climbing to {climb_m:.1f} m")
        else:
            self._start_segment(self._ref, (home_xy[0], home_xy[1], z), self._ref.yaw_rad)
            self._emit(mav.SEV_NOTICE, "Returning to launch")

    # --- the tick -------------------------------------------------------------------------
    def update(self, t_s: float, state: VehicleState, u1_applied_n: float) -> FlightOutput:
        self._t, self._state, self._u1_last = t_s, state, u1_applied_n
        if not self.armed:
            self.landed_state = LANDED_ON_GROUND
            return self._out(False, self._rest_here(), True)
        idle = self.landed_state == LANDED_ON_GROUND
        if idle:
            ref = self._rest_here()
            self._ref = ref
            return self._out(False, ref, True)
        if self.mode == "AUTO.LAND":
            ref = self._land_reference(t_s)
            stage = self._touchdown(t_s, state)
            if stage == TOUCHDOWN_LANDED:
                self._ref = ref
                self.landed_state = LANDED_ON_GROUND
                self.mode = "AUTO.LOITER"
                self._emit(mav.SEV_INFO, "Landing detected")
                self.disarm(force=True)
                if self.on_landed is not None:
                    self.on_landed()
                return self._out(False, ref, True)
            if stage == TOUCHDOWN_MAYBE:
                # PX4's "maybe landed": motors to idle while the detector confirms, so the
                # controller does not push (and saturate its moments) against the ground. A
                # false alarm in the air ends at once: falling is not "still".
                self._ref = ref
                return self._out(False, ref, True)
        elif self.mode == "OFFBOARD" and self._offboard is not None:
            sp = self._setpoint or OffboardSetpoint(position_m=self._ref.position_m)
            ref = self._offboard.update(t_s, sp)
        elif self._traj is not None:
            tt = t_s - self._traj_t0
            ref = self._traj.sample(tt)
            if self.mission_progress is not None and self._traj_name == "mission":
                self.mission_progress(tt)
            if tt >= self._traj.duration_s:
                self._emit(mav.SEV_INFO, f"Trajectory {self._traj_name} complete")
                mission_land = self._traj_name == "mission" and self._mission_land
                self._traj = None
                self._traj_done = True
                self._ref = ref
                if mission_land:
                    self.land()
                else:
                    # Brake to a stop from the trajectory's last state, as PX4's hold does;
                    # a target at the last point itself would mean turning back.
                    self.mode = "AUTO.LOITER"
                    self._brake()
                    ref = self._segment.sample(0.0) if self._segment is not None else ref
        elif self._segment is not None:
            tt = t_s - self._segment_t0
            ref = self._segment.sample(tt)
            if self._segment.done(tt) and self.mode == "AUTO.TAKEOFF":
                self.mode = "AUTO.LOITER"
                self.landed_state = LANDED_IN_AIR
                self._emit(mav.SEV_INFO, "Takeoff complete")
            elif self._segment.done(tt) and self.mode == "AUTO.RTL" and self._rtl_climbing:
                self._rtl_climbing = False  # at the return altitude: now home, at that height
                home = self._rtl_home or (0.0, 0.0)
                self._ref = ref
                self._start_segment(ref, (home[0], home[1], ref.position_m[2]), ref.yaw_rad)
            elif self._segment.done(tt) and self.mode == "AUTO.RTL":
                self._segment = None
                self._ref = ref
                self.land()
        else:
            ref = self._ref
        if self.landed_state == LANDED_TAKEOFF and state.position_m[2] > self.params.ground_alt_m:
            self.landed_state = LANDED_IN_AIR
        reset = self._was_idle or self._still_on_ground(state)
        self._was_idle = False
        self._ref = ref
        return self._out(True, ref, reset)

    # --- helpers --------------------------------------------------------------------------
    def _out(self, motors: bool, ref: Reference, reset: bool) -> FlightOutput:
        if not motors:
            self._was_idle = True
        return FlightOutput(motors, ref, reset, self.mode, self.landed_state)

    def _rest_here(self) -> Reference:
        s = self._state
        return Reference(position_m=s.position_m, yaw_rad=s.euler_rad[2])

    def _hold_here(self) -> None:
        self._ref = self._rest_here()
        self._segment = None

    def _brake(self) -> None:
        r = self._ref
        a = max(self.params.max_accel_xy_mps2, 1e-3)
        stop = tuple(
            r.position_m[i] + r.velocity_mps[i] * abs(r.velocity_mps[i]) / (2 * a) for i in range(3)
        )
        self._start_segment(r, stop, r.yaw_rad)  # type: ignore[arg-type]

    def _blend_time(self, gap_m: float) -> float:
        """Blend duration that keeps closing a gap_m jump within the speed and acceleration
        limits (a rest-to-rest quintic peaks at 1.875 d/T and 5.77 d/T^2), at least 2 s."""
        lim = self.limits
        a = min(lim.accel_xy_mps2, lim.accel_up_mps2)
        v = min(lim.speed_xy_mps, lim.speed_up_mps, lim.speed_down_mps)
        return max(2.0, 1.875 * gap_m / v, math.sqrt(5.7735 * gap_m / a))

    def _start_segment(
        self, start: Reference, target: tuple[float, float, float], yaw: float
    ) -> None:
        self._segment = Segment(start, target, yaw, self.limits)
        self._segment_t0 = self._t

    def _land_reference(self, t_s: float) -> Reference:
        # Velocity ramps to -land_speed within the vertical accel limit, x/y/yaw held. The
        # height follows the ramp but never goes below the estimate: PX4's land is a velocity
        # setpoint (its z setpoint is NaN), so nothing pulls the vehicle into the ground (a
        # reference below it) and nothing holds it up above the ground (one stopped at home's
        # height at arming, which the estimate's vertical wander misplaces by decimetres: the
        # position error then cancelled the descent error, the thrust stayed at hover, and the
        # land detector waited 1.6 s with the moments winding into their limit against the
        # pinned vehicle). The descent velocity stays until touchdown is detected: the
        # ground, not the reference, ends the descent.
        r0 = self._land_ref
        v = self.params.land_speed_mps
        a = self.params.max_accel_xy_mps2
        tt = max(0.0, t_s - self._land_t0)
        t_ramp = v / a
        if tt < t_ramp:
            dz, vz, az = -0.5 * a * tt * tt, -a * tt, -a
        else:
            dz, vz, az = -0.5 * a * t_ramp * t_ramp - v * (tt - t_ramp), -v, 0.0
        p = r0.position_m
        z = p[2] + dz
        z_est = self._state.position_m[2]
        if z < z_est:  # the vehicle lags the ramp: track the descent speed only
            z, az = z_est, 0.0
        return Reference(
            position_m=(p[0], p[1], z),
            velocity_mps=(0.0, 0.0, vz),
            accel_mps2=(0.0, 0.0, az),
            yaw_rad=r0.yaw_rad,
        )

    def _touchdown(self, t_s: float, s: VehicleState) -> int:
        """TOUCHDOWN_NONE, _MAYBE (ground contact: an impact, at once; or low thrust while
        still or held up, for GROUND_CONTACT_S) or _LANDED (contact for all of
        land_detect_time_s, still at the end)."""
        p = self.params
        v = s.velocity_mps
        still = math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2) < p.land_detect_speed_mps
        low_thrust = self._u1_last < p.land_detect_thrust_frac * self.hover_thrust_n
        rate = self._vz_rate_mps2(t_s, v[2])
        held_up = rate > -0.5 * (1.0 - p.land_detect_thrust_frac) * 9.81
        free_accel = 9.81 * (self._u1_last / self.hover_thrust_n - 1.0)  # up, m/s^2, in the air
        impact = rate > free_accel + IMPACT_MARGIN_MPS2
        if (impact or (low_thrust and (still or held_up))) and (t_s - self._land_t0) > 0.5:
            if self._land_since is None:
                self._land_since = t_s
            held = t_s - self._land_since
            if held >= p.land_detect_time_s and still:
                return TOUCHDOWN_LANDED
            return TOUCHDOWN_MAYBE if held >= GROUND_CONTACT_S or impact else TOUCHDOWN_NONE
        self._land_since = None
        return TOUCHDOWN_NONE

    def _still_on_ground(self, s: VehicleState) -> bool:
        """Taking off but not off the ground yet (within TAKEOFF_CLEAR_M of home's height,
        still): the controller is reset every tick, as PX4 resets its rate integrators while
        landed. The ground pins the vehicle while the thrust builds (0.75 s in `gs demo`,
        the paper's D_t pushing down), and meanwhile the observers and auxiliary states read
        the missing response as a disturbance and wound the moments into their limit."""
        if self.landed_state != LANDED_TAKEOFF:
            return False
        v = s.velocity_mps
        speed = math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
        low = s.position_m[2] < self._ground_z + TAKEOFF_CLEAR_M
        return low and speed < self.params.land_detect_speed_mps

    def _vz_rate_mps2(self, t_s: float, vz_mps: float) -> float:
        """Low-passed d(vz)/dt of the estimate (m/s^2), restarted after a pause in the ticks."""
        prev, self._vz_prev = self._vz_prev, (t_s, vz_mps)
        if prev is None or not 0.0 < t_s - prev[0] < 0.1:
            self._vz_rate = 0.0
            return 0.0
        dt = t_s - prev[0]
        a = min(1.0, dt / VZ_RATE_TAU_S)
        self._vz_rate += a * ((vz_mps - prev[1]) / dt - self._vz_rate)
        return self._vz_rate

    def _emit(self, severity: int, text: str) -> None:
        self.events.append(Event(severity, text))


@dataclass(frozen=True)
class Shifted:
    """A trajectory translated by `shift_m` (local ENU, m)."""

    inner: TrajectoryLike
    shift_m: tuple[float, float, float]

    @property
    def duration_s(self) -> float:
        return self.inner.duration_s

    def sample(self, t_s: float) -> Reference:
        r = self.inner.sample(t_s)
        p, d = r.position_m, self.shift_m
        return replace(r, position_m=(p[0] + d[0], p[1] + d[1], p[2] + d[2]))
