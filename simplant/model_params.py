"""The model's types and constants: the state and input tuples, and `ModelParams`.

Shared by the two derivatives (`simplant.model.derivative_paper`, `simplant.rigid_body`) so
neither imports the other's module for its types (no import circle).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

Vec3 = tuple[float, float, float]
State = tuple[float, float, float, float, float, float, float, float, float, float, float, float]
Inputs = tuple[float, float, float, float]
DisturbanceFn = Callable[[float], tuple[Vec3, Vec3]]  # t_s -> (D_t m/s^2, D_tau rad/s^2)

ZERO3: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class ModelParams:
    """Flattened, precomputed constants of one model (what the derivative reads).

    kd_* = k_d / m (1/s^2) and keta_* = k_eta / J (1/s^2): zero when uncertainty is off.
    """

    mass_kg: float = 0.8
    gravity_mps2: float = 9.81
    jx: float = 0.01567
    jy: float = 0.01567
    jz: float = 0.01567
    arm_length_m: float = 0.2
    kd_x: float = 0.0
    kd_y: float = 0.0
    kd_z: float = 0.0
    keta_x: float = 0.0
    keta_y: float = 0.0
    keta_z: float = 0.0
    rigid_body: bool = False


def make_params(vehicle, uncertainty=None) -> ModelParams:
    """ModelParams from a `VehicleParams` and an optional `UncertaintyParams` (None/disabled:
    no uncertainty terms)."""
    m = vehicle.mass_kg
    jx, jy, jz = vehicle.inertia_kgm2
    on = uncertainty is not None and uncertainty.enabled
    kd = uncertainty.k_d if on else ZERO3
    ke = uncertainty.k_eta if on else ZERO3
    return ModelParams(
        mass_kg=m,
        gravity_mps2=vehicle.gravity_mps2,
        jx=jx,
        jy=jy,
        jz=jz,
        arm_length_m=vehicle.arm_length_m,
        kd_x=kd[0] / m,
        kd_y=kd[1] / m,
        kd_z=kd[2] / m,
        keta_x=ke[0] / jx,
        keta_y=ke[1] / jy,
        keta_z=ke[2] / jz,
        rigid_body=vehicle.kinematics == "rigid_body",
    )


def disturbance_samples(
    dist: DisturbanceFn | None, t_s: float, h_s: float
) -> tuple[Vec3, Vec3, Vec3, Vec3, Vec3, Vec3]:
    """(D_t, D_tau) at t, t + h/2 and t + h for one RK4 step (k2 and k3 share the midpoint),
    flattened: (d0t, d0r, dmt, dmr, d1t, d1r). None: no disturbance, all zero."""
    if dist is None:
        return ZERO3, ZERO3, ZERO3, ZERO3, ZERO3, ZERO3
    d0t, d0r = dist(t_s)
    dmt, dmr = dist(t_s + 0.5 * h_s)
    d1t, d1r = dist(t_s + h_s)
    return d0t, d0r, dmt, dmr, d1t, d1r
