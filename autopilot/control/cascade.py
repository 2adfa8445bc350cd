"""The cascade both baselines share: position law -> specific thrust vector U_a ->
(u1, phi_d, theta_d) -> command filter -> attitude law -> moments -> saturation.

A baseline supplies two laws (accelerations out) and, if it keeps state, a hook that sees the
saturation of each period. Everything else -- the thrust/attitude extraction, the tilt limit,
the command filter, the nominal-model moments and the limits -- is the finite-time
controller's own code (autopilot.control.common), so a comparison differs only in the laws.
Frames: world ENU (z up), Euler ZYX; accelerations in m/s^2 and rad/s^2.
"""

from __future__ import annotations

import math
from typing import Any

from autopilot.control.common import (
    AttitudeReference,
    moments_from_angular_accel,
    saturate_inputs,
    thrust_attitude_from_accel,
)
from autopilot.control.params import CommandFilterParams, ControlParams
from autopilot.types import ControlOutput, Inputs, Reference, Vec3, VehicleState
from quadsil.frames import wrap_pi

Internals = dict[str, Any]


def position_errors(state: VehicleState, ref: Reference, i: int) -> tuple[float, float]:
    """(e, e_dot) of position axis i with e = actual - desired (m, m/s)."""
    return state.position_m[i] - ref.position_m[i], state.velocity_mps[i] - ref.velocity_mps[i]


def attitude_errors(eta: Vec3, om: Vec3, etad: Vec3, etad_dot: Vec3, i: int) -> tuple[float, float]:
    """(e, e_dot) of Euler axis i with e = actual - desired (rad, rad/s; yaw wrapped)."""
    e = eta[i] - etad[i]
    return (wrap_pi(e) if i == 2 else e), om[i] - etad_dot[i]


class CascadeController:
    """Base of the cascaded baselines. Subclasses set `name` and implement the two laws."""

    name = "cascade"

    def __init__(self, params: ControlParams | None, command_filter: CommandFilterParams) -> None:
        self.params = params or ControlParams()
        self.att_ref = AttitudeReference(command_filter.omega_n_radps, command_filter.zeta)
        self._tilt = math.radians(self.params.limits.tilt_max_deg)
        self._u_cmd: Inputs = (0.0, 0.0, 0.0, 0.0)  # the last update's commanded inputs

    @property
    def hover_thrust_n(self) -> float:
        """m g of the nominal vehicle (N)."""
        return self.params.vehicle.mass_kg * self.params.vehicle.g_mps2

    # --- the laws (subclasses) ---------------------------------------------------------
    def position_law(
        self, state: VehicleState, ref: Reference, dt_s: float
    ) -> tuple[Vec3, Internals]:
        """Commanded acceleration (world ENU, m/s^2, gravity NOT included) and internals."""
        raise NotImplementedError

    def attitude_law(
        self, eta: Vec3, om: Vec3, etad: Vec3, etad_dot: Vec3, etad_ddot: Vec3, dt_s: float
    ) -> tuple[Vec3, Internals]:
        """Commanded angular acceleration (rad/s^2 on Omega_dot) and internals."""
        raise NotImplementedError

    def saturated(self, u_cmd: Inputs, u_app: Inputs) -> None:
        """Called once per period with the commanded and the saturated inputs."""

    def applied(self, u_app: Inputs) -> None:
        """The inputs an output stage really applied (a motor mixer cut the last update's
        further than the limits): the saturation seen again, with these."""
        self.saturated(self._u_cmd, u_app)

    # --- the shared skeleton ---------------------------------------------------------------
    def reset(self) -> None:
        self.att_ref.reset()

    def finish(self) -> None:
        """Nothing deferred (autopilot.control.base.Controller.finish)."""

    def update(self, t_s: float, state: VehicleState, ref: Reference, dt_s: float) -> ControlOutput:
        lim, veh = self.params.limits, self.params.vehicle
        acc, internals = self.position_law(state, ref, dt_s)
        u1, phi_raw, theta_raw, *_ = thrust_attitude_from_accel(
            acc[0],
            acc[1],
            acc[2] + veh.g_mps2,
            ref.yaw_rad,
            veh.mass_kg,
            lim.ua_z_min_mps2,
            self._tilt,
        )
        etad, etad_dot, etad_ddot = self.att_ref.sample(
            phi_raw, theta_raw, ref.yaw_rad, ref.yaw_rate_radps, ref.yaw_accel_radps2
        )
        om = state.euler_rate_radps
        alpha, att_internals = self.attitude_law(
            state.euler_rad, om, etad, etad_dot, etad_ddot, dt_s
        )
        m2, m3, m4 = moments_from_angular_accel(alpha, om, veh.inertia_kgm2, veh.arm_m)
        u_cmd = self._u_cmd = (u1, m2, m3, m4)
        u_app = saturate_inputs(u_cmd, lim.thrust_min_n, lim.thrust_max_n, lim.moment_max)
        self.saturated(u_cmd, u_app)
        self.att_ref.advance(phi_raw, theta_raw, dt_s)
        internals.update(att_internals)
        internals.update(
            phi_d=etad[0],
            theta_d=etad[1],
            psi_d=etad[2],
            phi_d_raw=phi_raw,
            theta_d_raw=theta_raw,
        )
        return ControlOutput(u_cmd, u_app, internals)
