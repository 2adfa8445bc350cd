"""Controller parameters: dataclasses whose defaults are the paper's table (gains.toml mirrors
them), loaded with `quadsil.tomlconfig` so a bad file says 'file: key: problem'.

Vectors are diagonal entries (x, y, z) or (phi, theta, psi). The [vehicle] table is the NOMINAL
model the controller assumes; the autopilot never reads the plant's files.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from quadsil import tomlconfig
from quadsil.tomlconfig import spec

V3 = tuple[float, float, float]
DEFAULT_GAINS_PATH = Path(__file__).with_name("gains.toml")


# No gain, mass or limit of a ~1 kg quadrotor comes near this: a value above it is a typo or
# an attack (a PARAM_SET of 1e30), refused like a negative one.
ABSURD = 1e6


def _pos(unit: str = "", doc: str = "") -> dict:
    return spec(min=0.0, exclusive_min=True, max=ABSURD, unit=unit, doc=doc)


def _nonneg(unit: str = "", doc: str = "") -> dict:
    return spec(min=0.0, max=ABSURD, unit=unit, doc=doc)


@dataclass(frozen=True)
class VehicleNominal:
    mass_kg: float = field(default=0.8, metadata=_pos("kg", "nominal mass"))
    inertia_kgm2: V3 = field(
        default=(0.01567, 0.01567, 0.01567), metadata=_pos("kg m^2", "J diagonal")
    )
    arm_m: float = field(default=0.2, metadata=_pos("m", "arm length l"))
    g_mps2: float = field(default=9.81, metadata=_pos("m/s^2", "gravity"))


@dataclass(frozen=True)
class Limits:
    thrust_min_n: float = field(default=0.0, metadata=_nonneg("N", "lowest thrust"))
    thrust_max_n: float = field(default=9.0, metadata=_pos("N", "highest thrust"))
    moment_max: float = field(default=8.0, metadata=_pos("", "|u2|,|u3|,|u4| limit (paper units)"))
    ua_z_min_mps2: float = field(
        default=0.5, metadata=_pos("m/s^2", "floor of the vertical specific-thrust demand")
    )
    # MPC_TILTMAX_AIR: PX4's range [20, 89] deg, plus 90 deg, the paper's "no limit" by its
    # geometry (thrust may tilt to the horizontal: tan 90 deg never binds), the default; 0 is
    # refused (it used to mean "off"). PX4's own default is 45 deg.
    tilt_max_deg: float = field(
        default=90.0,
        metadata=spec(min=20.0, max=90.0, unit="deg", doc="tilt limit; 90 = none (paper)"),
    )

    def validate(self) -> None:
        if self.thrust_max_n <= self.thrust_min_n:
            raise ValueError("thrust_max_n must exceed thrust_min_n")


@dataclass(frozen=True)
class CommandFilterParams:
    omega_n_radps: float = field(default=50.0, metadata=_pos("rad/s", "natural frequency"))
    zeta: float = field(default=1.0, metadata=_pos("", "damping ratio"))


@dataclass(frozen=True)
class RBFParams:
    n_nodes: int = field(default=7, metadata=spec(min=1, max=64, doc="Gaussian nodes per network"))
    spread: float = field(
        default=1.5, metadata=_nonneg("", "centres in [-spread, spread] (diagonal)")
    )
    width: float = field(default=2.0, metadata=_pos("", "Gaussian width b"))


@dataclass(frozen=True)
class Ablation:
    """Switches for the paper's components (all on = the paper)."""

    network: bool = True
    observers: bool = True
    auxiliary: bool = True
    finite_time: bool = True


@dataclass(frozen=True)
class FiniteTimeGains:
    """The paper's table."""

    c1: V3 = field(default=(5.0, 5.0, 5.0), metadata=_pos("1/s", "position auxiliary c1"))
    c2: V3 = field(default=(5.0, 5.0, 5.0), metadata=_pos("1/s", "position auxiliary c2"))
    k1: V3 = field(default=(2.0, 3.0, 1.3), metadata=_pos("1/s"))
    k2: V3 = field(default=(4.0, 3.0, 4.0), metadata=_pos("1/s"))
    p1: V3 = field(default=(5.0, 5.0, 5.0), metadata=_pos("1/s", "attitude auxiliary p1"))
    p2: V3 = field(default=(5.0, 5.0, 5.0), metadata=_pos("1/s", "attitude auxiliary p2"))
    m1: V3 = field(default=(20.0, 20.0, 20.0), metadata=_pos("1/s"))
    m2: V3 = field(default=(30.0, 30.0, 30.0), metadata=_pos("1/s"))
    Lambda: float = field(default=1.0, metadata=_nonneg("", "position weight rate (Lambda = x I)"))
    Upsilon: float = field(
        default=1.0, metadata=_nonneg("", "attitude weight rate (Upsilon = x I)")
    )
    L1: V3 = field(default=(5.0, 5.0, 5.0), metadata=_pos("1/s", "position observer gain"))
    L2: V3 = field(default=(30.0, 30.0, 30.0), metadata=_pos("1/s", "attitude observer gain"))
    rho1: float = field(default=0.5, metadata=_nonneg("1/s", "position leakage"))
    rho2: float = field(default=0.5, metadata=_nonneg("1/s", "attitude leakage"))
    fa1: V3 = field(default=(1.0, 1.0, 1.0), metadata=_nonneg())
    fa2: V3 = field(default=(1.0, 1.0, 1.0), metadata=_nonneg())
    fb1: V3 = field(default=(1.0, 1.0, 1.0), metadata=_nonneg())
    fb2: V3 = field(default=(1.0, 1.0, 1.0), metadata=_nonneg())
    Va: float = field(default=0.9, metadata=spec(min=0.5, max=1.0, exclusive_min=True))
    sig_eps: float = field(default=1e-3, metadata=_pos("", "regularisation of sig' at 0"))
    rbf: RBFParams = field(default_factory=RBFParams)
    command_filter: CommandFilterParams = field(default_factory=CommandFilterParams)
    ablation: Ablation = field(default_factory=Ablation)


def _ft_tuned() -> FiniteTimeGains:
    # tuned by experiments/tuning.py (budget 25) on paper, train_gust_circle, train_heavier_hover
    return FiniteTimeGains(
        c1=(2.53397, 2.53397, 2.53397),
        c2=(2.53397, 2.53397, 2.53397),
        k1=(2.12945, 3.19417, 1.38414),
        k2=(4.2589, 3.19417, 4.2589),
        p1=(2.53397, 2.53397, 2.53397),
        p2=(2.53397, 2.53397, 2.53397),
        m1=(10.0, 10.0, 10.0),
        m2=(15.0, 15.0, 15.0),
        L1=(14.3016, 14.3016, 14.3016),
        L2=(19.8465, 19.8465, 19.8465),
        fa1=(0.637608, 0.637608, 0.637608),
        fa2=(0.637608, 0.637608, 0.637608),
        fb1=(0.637608, 0.637608, 0.637608),
        fb2=(0.637608, 0.637608, 0.637608),
    )


@dataclass(frozen=True)
class PIDAxes:
    kp: V3 = field(default=(1.0, 1.0, 1.0), metadata=_nonneg())
    ki: V3 = field(default=(0.0, 0.0, 0.0), metadata=_nonneg())
    kd: V3 = field(default=(0.0, 0.0, 0.0), metadata=_nonneg())
    i_max: V3 = field(
        default=(2.0, 2.0, 2.0), metadata=_nonneg("", "integral term clamp (output units)")
    )


def _pid_pos() -> PIDAxes:
    # tuned by experiments/tuning.py (budget 25): poles (s + w)^2 (s + a w), w 0.884, a 7.40
    return PIDAxes(
        kp=(12.3303, 12.3303, 12.3303),
        ki=(5.10267, 5.10267, 5.10267),
        kd=(8.30259, 8.30259, 8.30259),
        i_max=(1.43432, 1.43432, 1.43432),
    )


def _pid_att() -> PIDAxes:
    # tuned (budget 25): w 8.72 rad/s, a 1.04
    return PIDAxes(
        kp=(234.422, 234.422, 234.422),
        ki=(690.548, 690.548, 690.548),
        kd=(26.5217, 26.5217, 26.5217),
        i_max=(6.93957, 6.93957, 6.93957),
    )


@dataclass(frozen=True)
class PIDGains:
    """Cascaded PID: position PID -> specific thrust vector; Euler-angle PID -> angular accel.

    Outputs are accelerations (m/s^2, rad/s^2), turned into u1..u4 with the nominal model.
    Anti-windup: conditional integration (an axis' integrator holds while the actuator it feeds
    was saturated at the previous period) plus a clamp |I| <= i_max of the integral term.
    """

    position: PIDAxes = field(default_factory=_pid_pos)
    attitude: PIDAxes = field(default_factory=_pid_att)
    # add the reference acceleration (as the paper's alpha1_dot does)
    accel_feedforward: bool = True
    command_filter: CommandFilterParams = field(default_factory=CommandFilterParams)


@dataclass(frozen=True)
class SMCAxes:
    lam: V3 = field(default=(1.0, 1.0, 1.0), metadata=_pos("1/s", "sliding surface slope"))
    k_lin: V3 = field(default=(1.0, 1.0, 1.0), metadata=_nonneg("1/s", "linear reaching gain"))
    k_sw: V3 = field(default=(1.0, 1.0, 1.0), metadata=_nonneg("", "switching gain (accel units)"))
    phi: V3 = field(default=(0.1, 0.1, 0.1), metadata=_pos("", "boundary-layer width"))


def _smc_pos() -> SMCAxes:
    # tuned by experiments/tuning.py (budget 25) on paper, train_gust_circle, train_heavier_hover
    return SMCAxes(
        lam=(0.713042, 0.713042, 0.713042),
        k_lin=(1.3406, 1.3406, 1.3406),
        k_sw=(1.18187, 1.18187, 1.18187),
        phi=(0.0185278, 0.0185278, 0.0185278),
    )


def _smc_att() -> SMCAxes:
    # tuned by experiments/tuning.py (budget 25) on paper, train_gust_circle, train_heavier_hover
    return SMCAxes(
        lam=(56.717, 56.717, 56.717),
        k_lin=(13.9155, 13.9155, 13.9155),
        k_sw=(5, 5, 5),
        phi=(0.2, 0.2, 0.2),
    )


@dataclass(frozen=True)
class SMCGains:
    """Sliding mode: s = e_dot + lam e per axis, accel = ref_ddot - lam e_dot - k_lin s
    - k_sw sat(s/phi) (boundary layer phi instead of sign(s))."""

    position: SMCAxes = field(default_factory=_smc_pos)
    attitude: SMCAxes = field(default_factory=_smc_att)
    command_filter: CommandFilterParams = field(default_factory=CommandFilterParams)


@dataclass(frozen=True)
class ControlParams:
    """Everything in gains.toml."""

    vehicle: VehicleNominal = field(default_factory=VehicleNominal)
    limits: Limits = field(default_factory=Limits)
    ft: FiniteTimeGains = field(default_factory=FiniteTimeGains)
    # The same law with gains tuned by experiments/tuning.py (controller "ft_tuned"); the
    # dataclass default is the paper's table, gains.toml holds the tuned values.
    ft_tuned: FiniteTimeGains = field(default_factory=_ft_tuned)
    pid: PIDGains = field(default_factory=PIDGains)
    smc: SMCGains = field(default_factory=SMCGains)


def load_params(path: str | Path | None = None) -> ControlParams:
    """gains.toml (the shipped defaults) or another file with the same tables."""
    return tomlconfig.load(ControlParams, DEFAULT_GAINS_PATH if path is None else path)
