"""Vehicle and scenario files: TOML -> validated, frozen dataclasses.

Every field has a unit and a default in this one file. The defaults of `VehicleParams` are the
paper's vehicle (`simplant/vehicles/default.toml` says the same); the defaults of `Scenario` are
the paper's simulation section (`scenarios/paper.toml` says the same; tests check both).
Loading goes through `quadsil.tomlconfig`, so every error reads 'file: key: problem'.

Over 400 lines: the vehicle and scenario schema with its validation in one place, so every
key's unit, range and error message is defined once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from quadsil import wire
from quadsil.frames import GeoOrigin
from quadsil.tomlconfig import ConfigError as ConfigError
from quadsil.tomlconfig import load, spec

Vec3 = tuple[float, float, float]

PACKAGE_DIR = Path(__file__).resolve().parent
VEHICLES_DIR = PACKAGE_DIR / "vehicles"
DEFAULT_VEHICLE_FILE = VEHICLES_DIR / "default.toml"
# Scenario files live at the repository root (scenarios/); `Scenario()` is the paper's one, so
# an installed package without that folder still has its default.
SCENARIOS_DIR = PACKAGE_DIR.parent / "scenarios"

Kinematics = Literal["paper", "rigid_body"]
DisturbanceModel = Literal["paper", "constant", "off", "gust"]


def _pos(unit: str, doc: str = "") -> dict:
    return spec(min=0.0, exclusive_min=True, unit=unit, doc=doc)


def _nonneg(unit: str, doc: str = "") -> dict:
    return spec(min=0.0, unit=unit, doc=doc)


# --------------------------------------------------------------------------------------------
# vehicle
# --------------------------------------------------------------------------------------------
ActuatorMode = Literal["wrench", "quad_x"]


@dataclass(frozen=True, slots=True)
class ActuatorParams:
    """How HIL_ACTUATOR_CONTROLS drive the vehicle (`simplant --actuators` overrides `mode`).

    "wrench": controls[0..3] = (u1 / thrust_max_n, FRD moments / moment_max), quadsil's own.
    "quad_x": controls[0..3] = motors 1..4 in [0, 1], PX4's quad-x order and geometry from
    arm_length_m (`simplant.motors`); the px4/ parameter files are generated from these.
    """

    mode: ActuatorMode = field(default="wrench", metadata=spec(doc="wrench or quad_x"))
    motor_thrust_max_n: float = field(
        default=2.25, metadata=_pos("N", "quad_x: one motor's thrust at command 1")
    )
    yaw_moment_m: float = field(
        default=0.05, metadata=_nonneg("N m/N", "quad_x: rotor drag torque per N of thrust")
    )
    thrust_curve_factor: float = field(
        default=0.0,
        metadata=spec(min=0.0, max=1.0, doc="quad_x: f in T/Tmax = f u^2 + (1-f) u (THR_MDL_FAC)"),
    )
    time_constant_s: float = field(
        default=0.0, metadata=spec(min=0.0, max=1.0, unit="s", doc="quad_x: motor lag, 0 = none")
    )


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """The airframe: the paper's model parameters and the actuator limits."""

    name: str = field(default="paper", metadata=spec(doc="label for logs"))
    mass_kg: float = field(default=0.8, metadata=_pos("kg", "mass m"))
    inertia_kgm2: Vec3 = field(
        default=(0.01567, 0.01567, 0.01567), metadata=_pos("kg m^2", "J = diag(Jx, Jy, Jz)")
    )
    arm_length_m: float = field(default=0.2, metadata=_pos("m", "l in L = diag(l, l, 1)"))
    gravity_mps2: float = field(default=9.81, metadata=_nonneg("m/s^2", "g"))
    thrust_max_n: float = field(
        default=wire.THRUST_MAX_N, metadata=_pos("N", "u1 saturates to [0, thrust_max_n]")
    )
    moment_max: float = field(
        default=wire.MOMENT_MAX, metadata=_pos("", "|u2|, |u3|, |u4| saturate to moment_max")
    )
    kinematics: Kinematics = field(
        default="paper",
        metadata=spec(
            doc="'paper': eta_dot = Omega (literal); 'rigid_body': Omega = body rates, "
            "eta_dot = W(eta) Omega"
        ),
    )
    actuators: ActuatorParams = field(default_factory=ActuatorParams)


# --------------------------------------------------------------------------------------------
# scenario
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class HomeParams:
    """Geodetic origin of the local frame (GPS and barometer). Default: PX4 SITL's (Zurich)."""

    lat_deg: float = field(default=47.397742, metadata=spec(min=-89.9, max=89.9, unit="deg"))
    lon_deg: float = field(default=8.545594, metadata=spec(min=-180.0, max=180.0, unit="deg"))
    alt_m: float = field(default=488.0, metadata=spec(min=-400.0, max=10000.0, unit="m AMSL"))

    def origin(self) -> GeoOrigin:
        return GeoOrigin(self.lat_deg, self.lon_deg, self.alt_m)


@dataclass(frozen=True, slots=True)
class InitialState:
    """State at t = 0, internal frame (world ENU, z up)."""

    position_m: Vec3 = field(default=(2.0, 1.0, 0.0), metadata=spec(unit="m", doc="xi_0, ENU"))
    velocity_mps: Vec3 = field(default=(0.0, 0.0, 0.0), metadata=spec(unit="m/s", doc="beta_0"))
    euler_deg: Vec3 = field(
        default=(0.0, 0.0, 0.0),
        metadata=spec(min=-180.0, max=360.0, unit="deg", doc="eta_0 = (phi, theta, psi)"),
    )
    omega_radps: Vec3 = field(
        default=(0.0, 0.0, 0.0), metadata=spec(unit="rad/s", doc="Omega_0 (the model's Omega)")
    )

    def validate(self) -> None:
        if abs(self.euler_deg[0]) >= 90.0 or abs(self.euler_deg[1]) >= 90.0:
            raise ValueError("euler_deg: roll and pitch must be within (-90, 90) deg")

    @property
    def euler_rad(self) -> Vec3:
        return tuple(math.radians(a) for a in self.euler_deg)  # type: ignore[return-value]


@dataclass(frozen=True, slots=True)
class GroundParams:
    """Optional ground plane z = height_m: the vehicle rests on it and cannot sink through it."""

    enabled: bool = field(default=False, metadata=spec(doc="ground plane on"))
    height_m: float = field(default=0.0, metadata=spec(unit="m", doc="ground plane z, ENU"))


@dataclass(frozen=True, slots=True)
class UncertaintyParams:
    """The paper's unmodelled dynamics: Delta(xi) = k_d xi / m, Delta(eta) = k_eta eta / J."""

    enabled: bool = field(default=True, metadata=spec(doc="Delta(xi), Delta(eta) on"))
    k_d: Vec3 = field(default=(0.01, 0.01, 0.01), metadata=spec(unit="N/m", doc="k_dx,y,z"))
    k_eta: Vec3 = field(
        default=(0.012, 0.012, 0.012), metadata=spec(unit="N m/rad", doc="k_phi,theta,psi")
    )


@dataclass(frozen=True, slots=True)
class DisturbanceParams:
    """External disturbances D_t (m/s^2, world ENU) and D_tau (rad/s^2, on Omega_dot).

    model = "paper":    D_t,i = A_t,i sin(w_t,i t + phase_t,i), D_tau,i likewise with its own
                        amplitude, frequency and phase per axis (omega_radps and phase_rad
                        are the shorthand for every axis left out)
    model = "constant": D_t = force_constant_mps2, D_tau = torque_constant_radps2
    model = "gust":     constants above + a seeded sum of sinusoids per axis with the given
                        RMS and frequencies log-spaced in band_hz, random phases (seeded)
    model = "off":      zero
    """

    model: DisturbanceModel = field(
        default="paper", metadata=spec(doc="paper, constant, off or gust (see docs/model.md)")
    )
    force_amplitude_mps2: Vec3 = field(
        default=(1.0, 1.0, 1.0), metadata=spec(unit="m/s^2", doc="paper: A_t")
    )
    torque_amplitude_radps2: Vec3 = field(
        default=(4.0, 4.0, 4.0), metadata=spec(unit="rad/s^2", doc="paper: A_tau")
    )
    omega_radps: float = field(
        default=1.0, metadata=_nonneg("rad/s", "paper: sin(w t), shorthand for all six axes")
    )
    phase_rad: float = field(
        default=0.0, metadata=spec(unit="rad", doc="paper: phase, shorthand for all six axes")
    )
    # Per axis and per disturbance; each left out falls back on the scalar shorthand above.
    force_omega_radps: Vec3 | None = field(
        default=None, metadata=_nonneg("rad/s", "paper: w of D_t per axis (x, y, z)")
    )
    force_phase_rad: Vec3 | None = field(
        default=None, metadata=spec(unit="rad", doc="paper: phase of D_t per axis")
    )
    torque_omega_radps: Vec3 | None = field(
        default=None, metadata=_nonneg("rad/s", "paper: w of D_tau per axis (phi, theta, psi)")
    )
    torque_phase_rad: Vec3 | None = field(
        default=None, metadata=spec(unit="rad", doc="paper: phase of D_tau per axis")
    )
    force_constant_mps2: Vec3 = field(
        default=(0.0, 0.0, 0.0), metadata=spec(unit="m/s^2", doc="constant, gust: mean D_t")
    )
    torque_constant_radps2: Vec3 = field(
        default=(0.0, 0.0, 0.0), metadata=spec(unit="rad/s^2", doc="constant, gust: mean D_tau")
    )
    gust_force_rms_mps2: Vec3 = field(
        default=(0.5, 0.5, 0.2), metadata=_nonneg("m/s^2", "gust: RMS of D_t per axis")
    )
    gust_torque_rms_radps2: Vec3 = field(
        default=(0.5, 0.5, 0.2), metadata=_nonneg("rad/s^2", "gust: RMS of D_tau per axis")
    )
    gust_band_hz: tuple[float, float] = field(
        default=(0.05, 2.0), metadata=_pos("Hz", "gust: lowest and highest frequency")
    )
    gust_components: int = field(
        default=6, metadata=spec(min=1, max=64, doc="gust: sinusoids per axis")
    )
    start_s: float = field(
        default=0.0,
        metadata=_nonneg("s", "zero before this plant time, then D(t - start_s): any model"),
    )

    def sinusoid_axes(self) -> tuple[tuple[Vec3, Vec3, Vec3], tuple[Vec3, Vec3, Vec3]]:
        """model "paper": ((A, w, phase) of D_t, (A, w, phase) of D_tau), each a 3-vector,
        the scalar shorthand filled in where the per-axis key is left out."""
        w3, ph3 = (self.omega_radps,) * 3, (self.phase_rad,) * 3
        return (
            (self.force_amplitude_mps2, self.force_omega_radps or w3, self.force_phase_rad or ph3),
            (
                self.torque_amplitude_radps2,
                self.torque_omega_radps or w3,
                self.torque_phase_rad or ph3,
            ),
        )  # type: ignore[return-value]

    def validate(self) -> None:
        lo, hi = self.gust_band_hz
        if not lo <= hi:
            raise ValueError(f"gust_band_hz: lowest {lo:g} Hz above highest {hi:g} Hz")


@dataclass(frozen=True, slots=True)
class SensorParams:
    """Sensor rates, noise (1-sigma per sample, white) and constant biases. Body FRD / NED."""

    noise: bool = field(default=True, metadata=spec(doc="false: exact readings, no bias"))
    accel_noise_mps2: float = field(default=0.05, metadata=_nonneg("m/s^2", "per sample"))
    accel_bias_mps2: Vec3 = field(default=(0.0, 0.0, 0.0), metadata=spec(unit="m/s^2, FRD"))
    gyro_noise_radps: float = field(default=0.005, metadata=_nonneg("rad/s", "per sample"))
    gyro_bias_radps: Vec3 = field(default=(0.0, 0.0, 0.0), metadata=spec(unit="rad/s, FRD"))
    mag_rate_hz: float = field(default=100.0, metadata=_pos("Hz", "magnetometer updates"))
    mag_field_ned_gauss: Vec3 = field(
        default=(0.21, 0.015, 0.43), metadata=spec(unit="gauss", doc="Earth field, NED (Zurich)")
    )
    mag_noise_gauss: float = field(default=0.003, metadata=_nonneg("gauss", "per sample"))
    mag_bias_gauss: Vec3 = field(default=(0.0, 0.0, 0.0), metadata=spec(unit="gauss, FRD"))
    baro_rate_hz: float = field(default=50.0, metadata=_pos("Hz", "barometer updates"))
    baro_noise_hpa: float = field(default=0.01, metadata=_nonneg("hPa", "~8 cm of altitude"))
    baro_bias_hpa: float = field(default=0.0, metadata=spec(unit="hPa"))
    temperature_noise_c: float = field(default=0.05, metadata=_nonneg("degC"))
    gps_rate_hz: float = field(default=10.0, metadata=_pos("Hz", "GPS fixes"))
    gps_delay_s: float = field(
        default=0.0, metadata=spec(min=0.0, max=2.0, unit="s", doc="a fix describes t - delay")
    )
    gps_horizontal_noise_m: float = field(default=0.3, metadata=_nonneg("m", "N and E"))
    gps_vertical_noise_m: float = field(default=0.5, metadata=_nonneg("m"))
    gps_velocity_noise_mps: float = field(default=0.05, metadata=_nonneg("m/s", "per axis"))
    gps_eph_m: float = field(default=0.3, metadata=_nonneg("m", "reported HDOP-like accuracy"))
    gps_epv_m: float = field(default=0.5, metadata=_nonneg("m", "reported vertical accuracy"))
    gps_satellites: int = field(default=10, metadata=spec(min=0, max=255))
    gps_fix_type: int = field(default=3, metadata=spec(min=0, max=8, doc="3 = 3D fix"))


TrajectoryParam = float | str | bool | tuple[float, ...] | tuple[tuple[float, ...], ...]


@dataclass(frozen=True, slots=True)
class ReferenceParams:
    """What the vehicle is asked to fly: a trajectory of the autopilot's library by name, with
    its parameters (docs/controller.md, "Reference trajectories"), in the plant's frame and
    time (world ENU, t = 0 at the scenario's start). The plant never reads it; experiments and
    the SIL runs hand it to the controller side. Names and parameters are checked where the
    library is (experiments.scenario_reference), with the same 'file: key: problem' errors."""

    trajectory: str = field(default="paper", metadata=spec(doc="trajectory name (paper, step...)"))
    params: dict[str, TrajectoryParam] = field(
        default_factory=dict, metadata=spec(doc="its keyword parameters, e.g. end_m = [1, 0, 2]")
    )

    def validate(self) -> None:
        if not self.trajectory:
            raise ValueError("trajectory: must name a trajectory")
        if not isinstance(self.params, dict):
            raise ValueError(f"params: expected a table, got {type(self.params).__name__}")
        for k, v in self.params.items():
            if not isinstance(v, int | float | str | bool | list | tuple):
                raise ValueError(f"params.{k}: a number, string, bool or list, got {v!r}")


@dataclass(frozen=True, slots=True)
class Scenario:
    """One simulated flight: initial state, disturbances, uncertainty, sensors, duration.

    The defaults are the paper's simulation section (ground off: it flies below z = 0).
    """

    name: str = "paper"
    description: str = "Paper simulation: sinusoidal disturbances, linear uncertainties, no ground"
    duration_s: float = field(default=20.0, metadata=_pos("s", "length of the run"))
    physics_rate_hz: float = field(
        default=1000.0, metadata=spec(min=10.0, max=100000.0, unit="Hz", doc="RK4 rate")
    )
    home: HomeParams = field(default_factory=HomeParams)
    initial: InitialState = field(default_factory=InitialState)
    ground: GroundParams = field(default_factory=GroundParams)
    uncertainty: UncertaintyParams = field(default_factory=UncertaintyParams)
    disturbance: DisturbanceParams = field(default_factory=DisturbanceParams)
    sensors: SensorParams = field(default_factory=SensorParams)
    reference: ReferenceParams = field(default_factory=ReferenceParams)
    vehicle: str = field(
        default="",
        metadata=spec(
            doc="vehicle file or packaged name flown in this scenario; empty = the paper's"
            " (a --vehicle option overrides it)"
        ),
    )

    def validate(self) -> None:
        g = self.ground
        if g.enabled and self.initial.position_m[2] < g.height_m:
            raise ValueError("initial.position_m: starts below the ground plane (ground.height_m)")


# --------------------------------------------------------------------------------------------
# loading
# --------------------------------------------------------------------------------------------
def resolve(path: str | Path | None, kind: Literal["vehicle", "scenario"]) -> Path | None:
    """A path as given, or a bare name ('hover') looked up in the packaged folder."""
    if path is None:
        return DEFAULT_VEHICLE_FILE if kind == "vehicle" else None
    p = Path(path)
    if p.exists() or p.suffix or len(p.parts) > 1:
        return p
    folder = VEHICLES_DIR if kind == "vehicle" else SCENARIOS_DIR
    candidate = folder / f"{p.name}.toml"
    return candidate if candidate.exists() else p


def load_vehicle(path: str | Path | None = None) -> VehicleParams:
    """Vehicle file -> VehicleParams (None: the packaged paper vehicle). Raises ConfigError."""
    p = resolve(path, "vehicle")
    assert p is not None
    return _load(VehicleParams, p)


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Scenario file -> Scenario (None: the paper's scenario). Raises ConfigError."""
    p = resolve(path, "scenario")
    if p is None:
        return Scenario()
    if not p.exists():
        known = ", ".join(sorted(f.stem for f in SCENARIOS_DIR.glob("*.toml"))) or "none"
        raise ConfigError(str(p), "", f"no such scenario file; packaged scenarios: {known}")
    return _load(Scenario, p)


def vehicle_for(
    sc: Scenario, vehicle: str | Path | None = None, source: str | Path = "<scenario>"
) -> VehicleParams:
    """The vehicle a scenario flies: `vehicle` when given, else the scenario's `vehicle` key,
    else the paper's. A bad scenario vehicle reads 'scenario file: vehicle: ...'."""
    if vehicle is not None or not sc.vehicle:
        return load_vehicle(vehicle)
    try:
        return load_vehicle(sc.vehicle)
    except ConfigError as e:
        raise ConfigError(str(source), "vehicle", f"{sc.vehicle!r}: {e}") from None


def _load(cls, p: Path):
    return load(cls, p)


# --------------------------------------------------------------------------------------------
# documentation: the parameter tables of docs/model.md are generated here (a test compares)
# --------------------------------------------------------------------------------------------
def parameter_table(cls: type, prefix: str = "") -> list[str]:
    """Markdown rows 'key | default | unit | meaning' for a parameter dataclass, nested
    tables flattened as 'table.key'."""
    import dataclasses

    rows: list[str] = []
    for f in dataclasses.fields(cls):
        key = f"{prefix}{f.name}"
        default = (
            f.default_factory() if f.default is dataclasses.MISSING else f.default  # type: ignore[misc]
        )
        if dataclasses.is_dataclass(default):
            rows += parameter_table(type(default), f"{key}.")
            continue
        meta = f.metadata or {}
        shown = list(default) if isinstance(default, tuple) else default
        text = repr(shown).replace("'", '"') if not isinstance(shown, bool) else str(shown).lower()
        doc = str(meta.get("doc", "")).replace("|", "\\|")
        rows.append(f"| `{key}` | `{text}` | {meta.get('unit', '')} | {doc} |")
    return rows


def markdown_tables() -> str:
    """The vehicle and scenario parameter tables exactly as docs/model.md shows them."""
    head = ["| key | default | unit | meaning |", "|---|---|---|---|"]
    out = ["### Vehicle file (`simplant/vehicles/default.toml`)", "", *head]
    out += parameter_table(VehicleParams)
    out += ["", "### Scenario file (`scenarios/paper.toml`)", "", *head]
    out += parameter_table(Scenario)
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    print(markdown_tables(), end="")
