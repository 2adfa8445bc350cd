"""The quad-x motor mixer both sides share: the four motors' geometry, thrust per motor <->
the paper's inputs (u1..u4), and a wrench -> motor allocation with PX4's saturation priority.

simplant's `quad_x` actuators (simplant/motors.py) turn four motor commands into (u1..u4)
with `wrench_from_thrusts`; quadsil's autopilot with `--mixer VEHICLE_TOML` turns its
controller's (u1..u4) into those four commands with `motor_commands`, so both stacks (and
PX4) drive the same motors of the same vehicle file. Geometry, body FRD, metres, from the
centre of mass, motors in PX4's quad-x order (CA_ROTOR0..3 of airframe 10016):

    motor  position (FRD)     spin  yaw moment (FRD z) per N of thrust
      1    (+c, +c) front R   CCW   +k
      2    (-c, -c) rear L    CCW   +k
      3    (+c, -c) front L   CW    -k
      4    (-c, +c) rear R    CW    -k          c = l / sqrt(2), l = arm length

    u1 = sum T_i (N);  tau_FRD = (sum -py_i T_i, sum px_i T_i, sum km_i T_i) (N m)
    u2 = tau_x / l,  u3 = -tau_y / l,  u4 = -tau_z          (body FLU, as L = diag(l, l, 1))

Allocation (`allocate_thrusts`): a wrench within the motors' reach (every thrust of M u in
[0, T_max], M = B^-1, B: thrusts -> (u1..u4)) is allocated exactly. Otherwise, the order of
PX4's multicopter control allocator (ControlAllocationSequentialDesaturation, MC_AIRMODE 0):
first thrust + roll + pitch; if a motor leaves [0, T_max], shift along the thrust
column, downwards only (saturation never buys authority with extra thrust), then shrink
roll, then pitch, until they fit; then add yaw, and shrink it to fit (allowing 15 % above
T_max, as PX4 does, for some yaw at full thrust), and lower thrust once more if that left a
motor above T_max; finally clip to [0, T_max]. So near hover the yaw demand is what gives
way: the paper's 0.075 N m yaw disturbance is beyond four 2.25 N motors' ~0.058 N m there.
Each shift is the one of PX4's desaturation step: the gain that brings the worst motor back
in bounds, applied, then half the gain that remains (a second, damped pass). The exact first
case is the one difference from PX4, which runs the stages always: without yaw a motor may
leave its range that the full wrench keeps inside, and PX4 then alters a reachable wrench.

Pure functions; `Mixer` only holds the precomputed matrices.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from quadsil.tomlconfig import ConfigError

Inputs = tuple[float, float, float, float]
Motors = tuple[float, float, float, float]
Vec4 = list[float]

# PX4 quad-x order (CA_ROTOR0..3): unit position signs (x forward, y right) and spin (+1 CCW).
QUAD_X_LAYOUT: tuple[tuple[float, float, float], ...] = (
    (+1.0, +1.0, +1.0),
    (-1.0, -1.0, +1.0),
    (+1.0, -1.0, -1.0),
    (-1.0, +1.0, -1.0),
)
YAW_MARGIN = 0.15  # PX4: yaw may use 15 % of the range above full thrust before it is cut
_EPS = 1e-9


@dataclass(frozen=True, slots=True)
class Rotor:
    """One rotor: position (body FRD, m) and yaw moment per newton of thrust (m, + = CCW)."""

    px_m: float
    py_m: float
    km_m: float


def quad_x_rotors(arm_length_m: float, yaw_moment_m: float) -> tuple[Rotor, ...]:
    """The four rotors of a quad x with arms of `arm_length_m` at 45 deg, in PX4's order."""
    c = arm_length_m / math.sqrt(2.0)
    return tuple(Rotor(sx * c, sy * c, spin * yaw_moment_m) for sx, sy, spin in QUAD_X_LAYOUT)


def relative_thrust(u: float, curve_factor: float) -> float:
    """Command u in [0, 1] -> thrust / max thrust (PX4's THR_MDL_FAC model)."""
    return curve_factor * u * u + (1.0 - curve_factor) * u


def command_for_relative_thrust(r: float, curve_factor: float) -> float:
    """The inverse of `relative_thrust` on [0, 1]: the command giving thrust fraction r."""
    r = min(1.0, max(0.0, r))
    f = curve_factor
    if abs(f) < _EPS:
        return r
    # f u^2 + (1 - f) u - r = 0, the root in [0, 1]
    b = 1.0 - f
    return min(1.0, max(0.0, (-b + math.sqrt(b * b + 4.0 * f * r)) / (2.0 * f)))


def wrench_from_thrusts(
    thrusts_n: Sequence[float], rotors: Sequence[Rotor], arm_length_m: float
) -> Inputs:
    """Per-rotor thrusts (N) -> (u1 N, u2, u3, u4) in the paper's body-FLU convention."""
    u1 = tx = ty = tz = 0.0
    for t, r in zip(thrusts_n, rotors, strict=True):
        u1 += t
        tx -= r.py_m * t
        ty += r.px_m * t
        tz += r.km_m * t
    return (u1, tx / arm_length_m, -ty / arm_length_m, -tz)


def effectiveness(rotors: Sequence[Rotor], arm_length_m: float) -> list[Vec4]:
    """B (rows u1..u4, columns motors): (u1..u4) = B @ thrusts."""
    cols = [wrench_from_thrusts([float(i == j) for j in range(4)], rotors, arm_length_m)
            for i in range(4)]  # fmt: skip
    return [[cols[j][i] for j in range(4)] for i in range(4)]


def invert4(a: Sequence[Sequence[float]]) -> list[Vec4]:
    """The inverse of a 4 x 4 matrix (Gauss-Jordan, partial pivoting); ValueError if singular."""
    m = [list(map(float, row)) + [float(i == j) for j in range(4)] for i, row in enumerate(a)]
    for c in range(4):
        p = max(range(c, 4), key=lambda r: abs(m[r][c]))
        if abs(m[p][c]) < _EPS:
            raise ValueError("mixer: the motor layout cannot produce every axis (singular B)")
        m[c], m[p] = m[p], m[c]
        piv = m[c][c]
        m[c] = [v / piv for v in m[c]]
        for r in range(4):
            if r != c and m[r][c] != 0.0:
                f = m[r][c]
                m[r] = [v - f * w for v, w in zip(m[r], m[c], strict=True)]
    return [row[4:] for row in m]


def desaturation_gain(direction: Sequence[float], sp: Sequence[float], lo: float,
                      hi: float) -> float:  # fmt: skip
    """The multiple of `direction` that brings the motors of `sp` back into [lo, hi] as far as
    one shift along it can (0 when none is out): the most negative plus the most positive of
    the per-motor gains that would put each saturated motor on its bound."""
    k_min = k_max = 0.0
    for d, s in zip(direction, sp, strict=True):
        if abs(d) < _EPS:
            continue  # this motor cannot be moved along this direction
        if s < lo or s > hi:
            k = ((lo if s < lo else hi) - s) / d
            k_min, k_max = min(k_min, k), max(k_max, k)
    return k_min + k_max


def desaturate(sp: Vec4, direction: Sequence[float], lo: float, hi: float,
               reduce_only: bool = False) -> None:  # fmt: skip
    """Shift `sp` (in place) along `direction` to unsaturate it: the gain, then half the gain
    that remains. reduce_only: never a positive multiple (thrust is only ever lowered)."""
    k = desaturation_gain(direction, sp, lo, hi)
    if reduce_only and k > 0.0:
        return
    for i in range(4):
        sp[i] += k * direction[i]
    k = 0.5 * desaturation_gain(direction, sp, lo, hi)
    for i in range(4):
        sp[i] += k * direction[i]


def allocate_thrusts(u: Sequence[float], mix: Sequence[Sequence[float]],
                     thrust_max_n: float) -> Motors:  # fmt: skip
    """(u1 N, u2, u3, u4) -> per-motor thrusts in [0, thrust_max_n] N, thrust, roll and pitch
    before yaw (the module's docstring); `mix` = B^-1 (rows motors, columns u1..u4)."""
    lo, hi = 0.0, thrust_max_n
    full = [mix[i][0] * u[0] + mix[i][1] * u[1] + mix[i][2] * u[2] + mix[i][3] * u[3]
            for i in range(4)]  # fmt: skip
    if all(lo <= v <= hi for v in full):
        return tuple(full)  # type: ignore[return-value]  # within reach: exact
    col = [[mix[i][j] for i in range(4)] for j in range(4)]  # col[j]: motors per unit u_j
    sp = [col[0][i] * u[0] + col[1][i] * u[1] + col[2][i] * u[2] for i in range(4)]
    desaturate(sp, col[0], lo, hi, reduce_only=True)
    desaturate(sp, col[1], lo, hi)
    desaturate(sp, col[2], lo, hi)
    for i in range(4):
        sp[i] += col[3][i] * u[3]
    desaturate(sp, col[3], lo, hi + YAW_MARGIN * (hi - lo))
    desaturate(sp, col[0], lo, hi, reduce_only=True)
    return tuple(min(hi, max(lo, v)) for v in sp)  # type: ignore[return-value]


@dataclass(frozen=True, slots=True)
class MixerParams:
    """A quad x's motors (the vehicle file: `arm_length_m` and its [actuators] table)."""

    arm_length_m: float = 0.2
    motor_thrust_max_n: float = 2.25
    yaw_moment_m: float = 0.05
    thrust_curve_factor: float = 0.0


class Mixer:
    """(u1..u4) -> motor commands in [0, 1] and the wrench they make, for one vehicle."""

    def __init__(self, p: MixerParams) -> None:
        self.p = p
        self.rotors = quad_x_rotors(p.arm_length_m, p.yaw_moment_m)
        self.b = effectiveness(self.rotors, p.arm_length_m)
        self.mix = invert4(self.b)

    def thrusts(self, u: Sequence[float]) -> Motors:
        """Per-motor thrusts (N) for the wrench u, saturated with priority (allocate_thrusts)."""
        return allocate_thrusts(u, self.mix, self.p.motor_thrust_max_n)

    def commands_for(self, thrusts_n: Sequence[float]) -> Motors:
        """Per-motor thrusts (N) -> motor commands in [0, 1] (through the thrust curve)."""
        tmax, f = self.p.motor_thrust_max_n, self.p.thrust_curve_factor
        return tuple(command_for_relative_thrust(t / tmax, f) for t in thrusts_n)  # type: ignore[return-value]

    def wrench(self, thrusts_n: Sequence[float]) -> Inputs:
        """Per-motor thrusts (N) -> the wrench (u1..u4) they make."""
        return wrench_from_thrusts(thrusts_n, self.rotors, self.p.arm_length_m)

    def commands(self, u: Sequence[float]) -> Motors:
        """Motor commands in [0, 1] (HIL_ACTUATOR_CONTROLS controls[0..3]) for the wrench u."""
        return self.commands_for(self.thrusts(u))

    def achieved(self, u: Sequence[float]) -> Inputs:
        """The wrench the motors make for the demand u (what the saturation left of it)."""
        return self.wrench(self.thrusts(u))


def load_mixer_params(path: str | Path) -> MixerParams:
    """A vehicle TOML's quad-x motors (`arm_length_m`, [actuators] motor_thrust_max_n,
    yaw_moment_m, thrust_curve_factor): the file simplant's `quad_x` actuators read.
    ConfigError (a ValueError) naming the file, the key and the problem."""
    path = Path(path)
    src = str(path)
    try:
        doc = tomllib.loads(path.read_text())
    except OSError as e:
        raise ConfigError(src, "", f"cannot read the vehicle file ({e.strerror or e})") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(src, "", f"not valid TOML ({e})") from None
    act = doc.get("actuators")
    if not isinstance(act, dict) or act.get("mode") != "quad_x":
        raise ConfigError(src, "actuators.mode", "expected 'quad_x' (a quad-x vehicle file, "
                          "e.g. simplant/vehicles/quad_x.toml)")  # fmt: skip

    def number(table: dict, key: str, positive: bool = True) -> float:
        v = table.get(key.rpartition(".")[2])
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ConfigError(src, key, f"expected a finite number, got {v!r}")
        if positive and v <= 0.0:
            raise ConfigError(src, key, f"must be > 0, got {v!r}")
        return float(v)

    curve = number(act, "actuators.thrust_curve_factor", positive=False)
    if not 0.0 <= curve <= 1.0:
        raise ConfigError(src, "actuators.thrust_curve_factor", f"must be in [0, 1], got {curve!r}")
    return MixerParams(
        arm_length_m=number(doc, "arm_length_m"),
        motor_thrust_max_n=number(act, "actuators.motor_thrust_max_n"),
        yaw_moment_m=number(act, "actuators.yaw_moment_m"),
        thrust_curve_factor=curve,
    )
