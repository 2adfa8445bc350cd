"""The plant: model + disturbances + ground + saturation + sensors, stepped in simulation time.

This is the one code path both the `simplant` process (through `simplant.hil`) and offline
users (experiments, tests) run:

    plant = Plant.from_files(vehicle=None, scenario="scenarios/hover.toml", seed=0)
    for _ in range(n):
        state = plant.step((u1, u2, u3, u4), 0.004)   # inputs held over 4 ms, RK4 at 1 kHz
        frame = plant.sample_sensors()               # what HIL_SENSOR / HIL_GPS carry
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from simplant import model
from simplant.config import Scenario, VehicleParams, load_scenario, load_vehicle, vehicle_for
from simplant.disturbances import make_disturbance
from simplant.model import Inputs, State, Vec3
from simplant.sensors import SensorFrame, SensorModel

ZERO3: Vec3 = (0.0, 0.0, 0.0)
ZERO4: Inputs = (0.0, 0.0, 0.0, 0.0)
# A touchdown stops the vehicle at once (inelastic contact), which has no derivative for the
# accelerometer to sample. Its delta-v is reported as acceleration spread over this time (a
# landing gear that gives ~2 cm at 0.7 m/s), so an estimator integrating the IMU sees the stop
# (18 g in one 4 ms step would clip PX4's +-16 g IMU and throw EKF2 off instead).
TOUCHDOWN_STOP_S = 0.05


# Not frozen: this record is built every step, and a frozen dataclass's __init__ costs a call
# per field (~10x a plain one). Treat it as read-only (dataclasses.replace for a changed copy).
@dataclass(slots=True)
class PlantState:
    """True state after a step, internal frame (world ENU, body FLU, z up), with the inputs
    and the uncertainty/disturbance terms that entered the derivative at this state, so a
    harness can form the lumped disturbance the paper's observers estimate:
    lumped_t = d_t_mps2 + delta_xi_mps2, lumped_tau = d_tau_radps2 + delta_eta_radps2."""

    t_s: float
    position_m: Vec3  # xi, world ENU
    velocity_mps: Vec3  # beta, world ENU
    euler_rad: Vec3  # eta = (phi, theta, psi), ZYX of R_b^e; psi is not wrapped
    omega_radps: Vec3  # the model's Omega: eta_dot ("paper") or body FLU rates ("rigid_body")
    body_rate_radps: Vec3  # body FLU angular velocity consistent with the attitude motion
    euler_rate_radps: Vec3  # eta_dot
    accel_mps2: Vec3  # beta_dot, world ENU (0 while resting on the ground)
    u_commanded: Inputs  # as asked (N, moments)
    u_applied: Inputs  # after saturation
    d_t_mps2: Vec3
    d_tau_radps2: Vec3
    delta_xi_mps2: Vec3
    delta_eta_radps2: Vec3
    on_ground: bool

    @property
    def lumped_force_mps2(self) -> Vec3:
        """D_t + Delta(xi): what the position observer can at best estimate."""
        a, b = self.d_t_mps2, self.delta_xi_mps2
        return (a[0] + b[0], a[1] + b[1], a[2] + b[2])

    @property
    def lumped_torque_radps2(self) -> Vec3:
        """D_tau + Delta(eta): what the attitude observer can at best estimate."""
        a, b = self.d_tau_radps2, self.delta_eta_radps2
        return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


class Plant:
    """The simulated quadrotor. Deterministic for a given (vehicle, scenario, seed, ideal)."""

    def __init__(
        self,
        vehicle: VehicleParams | None = None,
        scenario: Scenario | None = None,
        seed: int = 0,
        ideal: bool = False,
        physics_rate_hz: float | None = None,
    ) -> None:
        self.vehicle = vehicle if vehicle is not None else load_vehicle(None)
        self.scenario = scenario if scenario is not None else Scenario()
        self.seed = int(seed)
        self.ideal = bool(ideal)
        rate = self.scenario.physics_rate_hz if physics_rate_hz is None else physics_rate_hz
        if not (math.isfinite(rate) and rate > 0.0):
            raise ValueError(f"physics_rate_hz must be a positive number, got {rate!r}")
        self.physics_rate_hz = float(rate)
        self.physics_period_s = 1.0 / self.physics_rate_hz
        sc = self.scenario
        self.params = model.make_params(self.vehicle, None if ideal else sc.uncertainty)
        self._f = model.derivative_fn(self.params)
        self._rk4 = model.rk4_fn(self.params)  # the same steps as rk4_step(self._f, ...)
        self._substeps: tuple[tuple[float, float], int] = ((-1.0, 0.0), 0)  # last (dt, rate), n
        self._ground_on = sc.ground.enabled
        self._ground_z = sc.ground.height_m
        self.reset()

    @classmethod
    def from_files(
        cls,
        vehicle: str | Path | None = None,
        scenario: str | Path | None = None,
        seed: int = 0,
        ideal: bool = False,
        physics_rate_hz: float | None = None,
    ) -> Plant:
        """Build from a vehicle and a scenario file (None: the paper's). Bare names such as
        'hover' are looked up among the packaged files; without `vehicle`, the scenario's own
        `vehicle` key (if any) names it. Raises ConfigError on a bad file."""
        sc = load_scenario(scenario)
        veh = vehicle_for(sc, vehicle, scenario or "<paper scenario>")
        return cls(veh, sc, seed, ideal, physics_rate_hz)

    # -- lifecycle -------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the scenario's initial state and t = 0, with the same seed (so the same
        noise and gusts follow)."""
        sc = self.scenario
        ss = np.random.SeedSequence(self.seed)
        rng_sensors, rng_dist = (np.random.default_rng(s) for s in ss.spawn(2))
        self._dist = None if self.ideal else make_disturbance(sc.disturbance, rng_dist)
        self.sensors = SensorModel(
            sc.sensors,
            sc.home.origin(),
            self.vehicle.gravity_mps2,
            rng_sensors,
            noise=not self.ideal,
        )
        ini = sc.initial
        self._s: State = (*ini.position_m, *ini.velocity_mps, *ini.euler_rad, *ini.omega_radps)
        self._k = 0  # physics substeps since t = 0 (time is k / rate, free of drift)
        self._on_ground = self._ground_on and ini.position_m[2] <= self._ground_z + 1e-9
        if self._on_ground:
            self._s = self._pinned(self._s)
        self._impact_mps2: Vec3 = ZERO3  # touchdown delta-v / TOUCHDOWN_STOP_S, ENU
        self._impact_left_s = 0.0
        self._pinned_dv: Vec3 | None = None  # delta-v of the touchdowns in this step, ENU
        self._state = self._make_state(ZERO4, ZERO4)
        self.sensors.prime(self._state)

    # -- stepping --------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        return self._k * self.physics_period_s

    @property
    def state(self) -> PlantState:
        return self._state

    def substeps(self, dt_s: float) -> int:
        """Number of physics periods in dt_s; ValueError unless dt_s is a positive multiple."""
        x = dt_s * self.physics_rate_hz
        n = round(x)
        if n < 1 or abs(x - n) > 1e-6 * max(1.0, x):
            raise ValueError(
                f"dt_s = {dt_s!r} s is not a positive multiple of the physics period "
                f"{self.physics_period_s:g} s ({self.physics_rate_hz:g} Hz)"
            )
        return n

    def step(self, u_cmd, dt_s: float) -> PlantState:
        """Advance by dt_s with u_cmd = (u1 N, u2, u3, u4) held; saturation applied here."""
        last, n = self._substeps
        if last != (dt_s, self.physics_rate_hz):
            n = self.substeps(dt_s)
            self._substeps = ((dt_s, self.physics_rate_hz), n)
        u_c: Inputs = tuple(map(float, u_cmd))  # type: ignore[assignment]
        if len(u_c) != 4:
            raise ValueError(f"u_cmd needs 4 values, got {len(u_c)}")
        v = self.vehicle
        u_a = model.saturate(u_c, v.thrust_max_n, v.moment_max)
        dist, h = self._dist, self.physics_period_s
        s, k = self._s, self._k
        rk4 = self._rk4
        if not self._ground_on:
            for _ in range(n):
                s = rk4(s, u_a, k * h, h, dist)
                k += 1
        else:
            for _ in range(n):
                s = self._ground_substep(s, u_a, k * h, h)
                k += 1
        self._s, self._k = s, k
        self._state = self._make_state(u_c, u_a)
        dv = self._pinned_dv
        if dv is not None:  # touched down in this step (perhaps lifting off again within it)
            # what is still to report of an earlier touchdown, plus this one's delta-v
            left = self._impact_left_s
            m = self._impact_mps2
            self._impact_mps2 = tuple((m[i] * left + dv[i]) / TOUCHDOWN_STOP_S for i in range(3))  # type: ignore[assignment]
            self._impact_left_s = TOUCHDOWN_STOP_S
            self._pinned_dv = None
        if self._impact_left_s > 0.0:  # exactly delta-v in all, whatever the step length
            dt = n * h
            w = min(dt, self._impact_left_s) / dt
            self._impact_left_s -= w * dt
            a, d = self._state.accel_mps2, self._impact_mps2
            self._state = replace(
                self._state, accel_mps2=(a[0] + w * d[0], a[1] + w * d[1], a[2] + w * d[2])
            )
        return self._state

    def sample_sensors(self) -> SensorFrame:
        """The sensor frame at the current state (call once per HIL exchange, after step)."""
        return self.sensors.sample(self._state)

    # -- ground ----------------------------------------------------------------------------
    def _pinned(self, s: State) -> State:
        """At rest on the ground: on the plane, all velocities and rates zero (static
        friction holds it; roll, pitch and yaw stay as they were)."""
        return (s[0], s[1], self._ground_z, 0.0, 0.0, 0.0, s[6], s[7], s[8], 0.0, 0.0, 0.0)

    def _free_vertical_accel(self, s: State, u: Inputs, t_s: float) -> float:
        d_t, d_tau = self._dist(t_s) if self._dist is not None else (ZERO3, ZERO3)
        return self._f(s, u, self.params, d_t, d_tau)[5]

    def _ground_substep(self, s: State, u: Inputs, t_s: float, h: float) -> State:
        if self._on_ground:
            if self._free_vertical_accel(s, u, t_s) <= 0.0:
                return s  # the normal force carries the rest: it stays put
            self._on_ground = False  # lift-off
        s = self._rk4(s, u, t_s, h, self._dist)
        if s[2] < self._ground_z:
            # inelastic touchdown: stops on the plane. Its delta-v is kept for the IMU even if
            # the vehicle lifts off again before the step ends (thrust + disturbance near m g
            # bounce it between ground and air: the step's end state then says "flying", and
            # a 0.5 m/s stop went unreported: the estimate sank on through the ground)
            dv = self._pinned_dv or ZERO3
            self._pinned_dv = (dv[0] - s[3], dv[1] - s[4], dv[2] - s[5])
            self._on_ground = True
            s = self._pinned(s)
        return s

    # -- the reported state ----------------------------------------------------------------
    def _make_state(self, u_c: Inputs, u_a: Inputs) -> PlantState:
        s, p = self._s, self.params
        t = self.t_s
        d_t, d_tau = self._dist(t) if self._dist is not None else (ZERO3, ZERO3)
        dx, de = model.uncertainty_terms(s, p)
        sd = (0.0,) * 12 if self._on_ground else self._f(s, u_a, p, d_t, d_tau)
        phi, th = s[6], s[7]
        omega = (s[9], s[10], s[11])
        eta_dot = (sd[6], sd[7], sd[8])
        body = omega if p.rigid_body else model.body_rates_from_euler_rates(phi, th, eta_dot)
        return PlantState(
            t_s=t,
            position_m=(s[0], s[1], s[2]),
            velocity_mps=(s[3], s[4], s[5]),
            euler_rad=(phi, th, s[8]),
            omega_radps=omega,
            body_rate_radps=body,
            euler_rate_radps=eta_dot,
            accel_mps2=(sd[3], sd[4], sd[5]),
            u_commanded=u_c,
            u_applied=u_a,
            d_t_mps2=tuple(d_t),  # type: ignore[arg-type]
            d_tau_radps2=tuple(d_tau),  # type: ignore[arg-type]
            delta_xi_mps2=dx,
            delta_eta_radps2=de,
            on_ground=self._on_ground,
        )

    def set_state(self, **changes) -> None:
        """Overwrite parts of the current true state (position_m, velocity_mps, euler_rad,
        omega_radps) for tests and what-if studies; time and inputs are kept."""
        s = list(self._s)
        slots = {"position_m": 0, "velocity_mps": 3, "euler_rad": 6, "omega_radps": 9}
        for name, value in changes.items():
            if name not in slots:
                raise TypeError(f"unknown state field {name!r} (known: {', '.join(slots)})")
            i = slots[name]
            s[i : i + 3] = [float(c) for c in value]
        self._s = tuple(s)  # type: ignore[assignment]
        self._on_ground = self._ground_on and self._s[2] <= self._ground_z + 1e-9
        st = self._state
        self._state = self._make_state(st.u_commanded, st.u_applied)
