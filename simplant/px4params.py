"""PX4 parameters matching a quad_x vehicle file, so PX4's model of the airframe cannot drift.

    python -m simplant.px4params [VEHICLE] [--out FILE]   # default: quad_x -> px4/quad_x.params

The output is `NAME=value` lines (and `#` comments), applied to PX4 SITL as environment
variables `PX4_PARAM_NAME=value` (PX4's rcS `param set`s them after the airframe defaults;
`gs sitl --autopilot px4` does this). A test checks that the shipped px4/quad_x.params is what
this module generates from simplant/vehicles/quad_x.toml.

What is derived and how (m g = weight, T = one motor's maximum thrust, f = thrust curve):
- CA_ROTOR0..3_PX/PY/KM: the rotor positions (FRD, m) and yaw moment ratios of
  `simplant.motors.quad_x_rotors`; PX4 normalises the allocation, so only their shape and
  the KM signs matter (values within 1e-4 of 0 are sent as 1e-4: PX4's `param set` ignores a
  value equal to the firmware default, which the airframe then overrides).
- MPC_THR_HOVER: the command that makes 4 T r(u) = m g (r: PX4's THR_MDL_FAC model).
- MPC_TILTMAX_AIR / MPC_MAN_TILT_MAX: half the tilt at which the thrust can no longer hold
  altitude (acos(hover thrust fraction)), so a tilted climb keeps a margin.
- MPC_ACC_UP_MAX, MPC_Z_VEL_MAX_UP, MPC_Z_V_AUTO_UP, MPC_TKO_SPEED: 70 % of the vertical
  acceleration margin at full thrust, level (g (1 / hover fraction - 1)), and speeds to match.
- MPC_ACC_HOR_MAX / MPC_ACC_HOR: 75 % / 55 % of g tan(tilt limit).
- MC_ROLLRATE_K / MC_PITCHRATE_K: PX4's default rate gains are tuned for Gazebo's iris, whose
  roll/pitch acceleration per unit of normalised torque is about 126 rad/s^2; K scales them
  by 126 / b with b this vehicle's (PX4 maps a unit roll command to +-1/sqrt(2) per motor on
  a quad x). Yaw keeps K = 1 (b 28.7 vs the iris' 36: close enough, yaw has the least
  authority and the lowest priority).
These are starting points derived from the physics, flown on simplant (docs/px4.md); they
are not an autotune.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from simplant.config import VehicleParams, load_vehicle, resolve
from simplant.motors import quad_x_rotors

REPO_DIR = Path(__file__).resolve().parent.parent
PX4_DIR = REPO_DIR / "px4"
IRIS_RATE_GAIN_RADPS2 = 126.0  # Gazebo iris: (134 roll + 118 pitch) / 2, per unit torque
PX4_PARAM_EPS = 1e-4  # stands in for 0 (see the module docstring)


def hover_command(vehicle: VehicleParams) -> float:
    """The motor command (all four equal) that holds the weight."""
    a = vehicle.actuators
    r = vehicle.mass_kg * vehicle.gravity_mps2 / (4.0 * a.motor_thrust_max_n)
    if r >= 1.0:
        raise ValueError(f"vehicle {vehicle.name!r}: the motors cannot lift it (hover {r:.3f})")
    f = a.thrust_curve_factor
    if f == 0.0:
        return r
    return (-(1.0 - f) + math.sqrt((1.0 - f) ** 2 + 4.0 * f * r)) / (2.0 * f)


def roll_gain_radps2(vehicle: VehicleParams) -> float:
    """Roll acceleration per unit of PX4's normalised roll torque (rad/s^2)."""
    a = vehicle.actuators
    rotors = quad_x_rotors(vehicle.arm_length_m, a.yaw_moment_m)
    delta_n = a.motor_thrust_max_n / math.sqrt(2.0)  # +-1/sqrt(2) of full thrust per motor
    torque = sum(abs(r.py_m) * delta_n for r in rotors)
    return torque / vehicle.inertia_kgm2[0]


def _nz(x: float) -> float:
    return math.copysign(PX4_PARAM_EPS, x) if abs(x) < PX4_PARAM_EPS else x


def px4_parameters(vehicle: VehicleParams) -> dict[str, float]:
    """PX4 parameter name -> value for this vehicle (a quad_x one)."""
    if vehicle.actuators.mode != "quad_x":
        raise ValueError(f"vehicle {vehicle.name!r}: actuators.mode must be quad_x for PX4")
    a = vehicle.actuators
    g = vehicle.gravity_mps2
    out: dict[str, float] = {"CA_ROTOR_COUNT": 4}
    for i, r in enumerate(quad_x_rotors(vehicle.arm_length_m, a.yaw_moment_m)):
        out[f"CA_ROTOR{i}_PX"] = round(_nz(r.px_m), 4)
        out[f"CA_ROTOR{i}_PY"] = round(_nz(r.py_m), 4)
        out[f"CA_ROTOR{i}_KM"] = round(_nz(r.km_m), 4)
    hover = hover_command(vehicle)
    frac = vehicle.mass_kg * g / (4.0 * a.motor_thrust_max_n)  # hover thrust / max thrust
    tilt = 0.5 * math.degrees(math.acos(frac))
    acc_up = 0.7 * g * (1.0 / frac - 1.0)
    acc_hor = g * math.tan(math.radians(tilt))
    k_rate = IRIS_RATE_GAIN_RADPS2 / roll_gain_radps2(vehicle)
    out |= {
        "THR_MDL_FAC": round(a.thrust_curve_factor, 3),
        "MPC_THR_HOVER": round(hover, 3),
        "MPC_TILTMAX_AIR": round(tilt),
        "MPC_MAN_TILT_MAX": round(tilt),
        "MPC_ACC_UP_MAX": round(acc_up, 2),
        "MPC_Z_VEL_MAX_UP": round(acc_up, 1),
        "MPC_Z_V_AUTO_UP": round(acc_up, 1),
        "MPC_TKO_SPEED": round(0.8 * acc_up, 1),
        "MPC_ACC_HOR_MAX": round(0.75 * acc_hor, 1),
        "MPC_ACC_HOR": round(0.55 * acc_hor, 1),
        "MC_ROLLRATE_K": round(k_rate, 2),
        "MC_PITCHRATE_K": round(k_rate, 2),
    }
    return out


def render(vehicle: VehicleParams, source: str) -> str:
    """The parameter file's text (`source`: the vehicle file as the header names it)."""
    lines = [
        f"# PX4 parameters for simplant's vehicle {vehicle.name!r}, generated from {source}",
        "# by `python -m simplant.px4params`: do not edit (a test checks they match).",
        "# Each line NAME=value becomes PX4_PARAM_NAME=value (gs sitl --autopilot px4).",
    ]
    for name, value in px4_parameters(vehicle).items():
        text = f"{value:g}" if isinstance(value, float) else str(value)
        lines.append(f"{name}={text}")
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m simplant.px4params", description=__doc__)
    p.add_argument("vehicle", nargs="?", default="quad_x", help="vehicle TOML or name")
    p.add_argument("--out", default=None, help="file to write (default px4/<name>.params)")
    args = p.parse_args(argv)
    path = resolve(args.vehicle, "vehicle")
    vehicle = load_vehicle(path)
    source = _shown(path)
    out = Path(args.out) if args.out else PX4_DIR / f"{vehicle.name}.params"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(render(vehicle, source))
    print(f"wrote {out}")
    return 0


def _shown(path: Path | None) -> str:
    p = Path(path).resolve() if path is not None else Path()
    try:
        return str(p.relative_to(REPO_DIR))
    except ValueError:
        return p.name


if __name__ == "__main__":
    sys.exit(main())
