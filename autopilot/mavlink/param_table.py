"""The MAVLink parameter table: one name (<= 16 chars) per settable dataclass field.

Each `ParamDef` maps a parameter name to a field of `AutopilotParams` ("autopilot") or
`ControlParams` ("control"), with the element index for 3-vectors. Meaning, unit, default and
range are read from the field's `quadsil.tomlconfig.spec` metadata, so they have one home: the
dataclass. Names follow PX4 where PX4 has the same parameter (MIS_TAKEOFF_ALT, MPC_XY_VEL_MAX,
COM_OF_LOSS_T, ...; same unit, enum values where they apply); the rest are QS_* (autopilot),
FT_*, PID_*, SMC_* (controllers). Vector suffixes: _X/_Y/_Z for position axes, _R/_P/_Y for
attitude axes (roll, pitch, yaw).

Wire types follow PX4: floats are MAV_PARAM_TYPE_REAL32; ints, enums and bools are
MAV_PARAM_TYPE_INT32 with the integer's bytes carried in param_value ("bytewise", what PX4,
QGroundControl and MAVSDK use for a PX4 autopilot). String choices (controller, estimator) are
enums whose value is the index into the choices. `docs/parameters.md` is generated from here.
"""

from __future__ import annotations

import dataclasses
import math
import struct
import typing
from dataclasses import dataclass
from typing import Any

from autopilot.control.params import ControlParams
from autopilot.params import AutopilotParams

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9
NAME_MAX = 16

POS_AXES = ("X", "Y", "Z")
ATT_AXES = ("R", "P", "Y")

ROOTS: dict[str, type] = {"autopilot": AutopilotParams, "control": ControlParams}


@dataclass(frozen=True)
class ParamDef:
    """One parameter. kind: "float" | "int" | "bool" | "enum" (index into `choices`)."""

    name: str
    root: str
    path: tuple[str, ...]
    index: int | None
    kind: str
    in_flight: bool
    doc: str
    unit: str
    default: float
    min: float | None
    max: float | None
    exclusive_min: bool
    choices: tuple[Any, ...] | None
    reboot: bool = False

    @property
    def mav_type(self) -> int:
        return MAV_PARAM_TYPE_REAL32 if self.kind == "float" else MAV_PARAM_TYPE_INT32

    @property
    def key(self) -> str:
        """Dotted dataclass path, e.g. control.ft.k1[0]."""
        k = ".".join((self.root, *self.path))
        return k if self.index is None else f"{k}[{self.index}]"


def _field(cls: type, path: tuple[str, ...]) -> tuple[Any, dataclasses.Field, Any]:
    """(type hint, Field, default value) of the field at `path` inside dataclass `cls`."""
    obj: Any = cls()
    for name in path[:-1]:
        obj = getattr(obj, name)
    hints = typing.get_type_hints(type(obj))
    f = next(f for f in dataclasses.fields(obj) if f.name == path[-1])
    return hints[path[-1]], f, getattr(obj, path[-1])


def _as_number(kind: str, value: Any, choices: tuple[Any, ...] | None) -> float:
    if kind == "enum" and choices is not None and not isinstance(value, int | float):
        return float(choices.index(value))
    return float(value)


def _make(
    name: str,
    root: str,
    dotted: str,
    in_flight: bool,
    index: int | None = None,
    doc: str = "",
    reboot: bool = False,
    unit: str = "",
) -> ParamDef:
    path = tuple(dotted.split("."))
    hint, f, default = _field(ROOTS[root], path)
    meta = dict(f.metadata) if f.metadata else {}
    choices = meta.get("choices")
    if typing.get_origin(hint) is tuple:
        hint = typing.get_args(hint)[index or 0]
        default = default[index]
    if hint is bool:
        kind = "bool"
    elif hint is str:
        if not choices:
            raise ValueError(f"{name}: a string field needs choices to be a parameter")
        kind = "enum"
    elif hint is int:
        kind = "enum" if choices else "int"
    else:
        kind = "float"
    return ParamDef(
        name=name,
        root=root,
        path=path,
        index=index,
        kind=kind,
        in_flight=in_flight,
        doc=doc or meta.get("doc", "") or path[-1].replace("_", " "),
        unit=unit or meta.get("unit", ""),
        default=_as_number(kind, default, choices),
        min=meta.get("min"),
        max=meta.get("max"),
        exclusive_min=bool(meta.get("exclusive_min")),
        choices=tuple(choices) if choices else None,
        reboot=reboot,
    )


def _vec(
    prefix: str, root: str, dotted: str, axes: tuple[str, ...], in_flight: bool, doc: str = ""
) -> list[ParamDef]:
    base = doc or _make(prefix, root, dotted, in_flight, 0).doc
    return [
        _make(f"{prefix}_{a}", root, dotted, in_flight, i, f"{base} ({a})")
        for i, a in enumerate(axes)
    ]


def _ft() -> list[ParamDef]:
    c = "control"
    out: list[ParamDef] = []
    for g in ("c1", "c2", "k1", "k2", "L1", "fa1", "fb1"):
        out += _vec(f"FT_{g.upper()}", c, f"ft.{g}", POS_AXES, True, f"finite-time {g}")
    for g in ("p1", "p2", "m1", "m2", "L2", "fa2", "fb2"):
        out += _vec(f"FT_{g.upper()}", c, f"ft.{g}", ATT_AXES, True, f"finite-time {g}")
    out += [
        _make("FT_LAMBDA", c, "ft.Lambda", True),
        _make("FT_UPSILON", c, "ft.Upsilon", True),
        _make("FT_RHO1", c, "ft.rho1", True),
        _make("FT_RHO2", c, "ft.rho2", True),
        _make("FT_VA", c, "ft.Va", True, doc="finite-time exponent Va"),
        _make("FT_SIG_EPS", c, "ft.sig_eps", True),
        # the network's layout: changing it mid-flight would reinterpret learnt weights
        _make("FT_RBF_N", c, "ft.rbf.n_nodes", False),
        _make("FT_RBF_SPREAD", c, "ft.rbf.spread", False),
        _make("FT_RBF_WIDTH", c, "ft.rbf.width", False),
        _make("FT_CF_OMEGA", c, "ft.command_filter.omega_n_radps", True, doc="command filter"),
        _make("FT_CF_ZETA", c, "ft.command_filter.zeta", True, doc="command filter damping"),
        _make("FT_ABL_NET", c, "ft.ablation.network", False, doc="ablation: RBF network on"),
        _make("FT_ABL_OBS", c, "ft.ablation.observers", False, doc="ablation: observers on"),
        _make("FT_ABL_AUX", c, "ft.ablation.auxiliary", False, doc="ablation: auxiliary on"),
        _make("FT_ABL_FT", c, "ft.ablation.finite_time", False, doc="ablation: sig terms on"),
    ]
    return out


def _pid() -> list[ParamDef]:
    out: list[ParamDef] = []
    for loop, axes, tag in (("position", POS_AXES, "POS"), ("attitude", ATT_AXES, "ATT")):
        for g, short in (("kp", "KP"), ("ki", "KI"), ("kd", "KD"), ("i_max", "IMAX")):
            out += _vec(
                f"PID_{tag}_{short}", "control", f"pid.{loop}.{g}", axes, True, f"PID {loop} {g}"
            )
    out += [
        _make("PID_ACC_FF", "control", "pid.accel_feedforward", True, doc="PID accel feed-forward"),
        _make("PID_CF_OMEGA", "control", "pid.command_filter.omega_n_radps", True),
        _make("PID_CF_ZETA", "control", "pid.command_filter.zeta", True),
    ]
    return out


def _smc() -> list[ParamDef]:
    out: list[ParamDef] = []
    for loop, axes, tag in (("position", POS_AXES, "POS"), ("attitude", ATT_AXES, "ATT")):
        for g, short in (("lam", "LAM"), ("k_lin", "KLIN"), ("k_sw", "KSW"), ("phi", "PHI")):
            out += _vec(f"SMC_{tag}_{short}", "control", f"smc.{loop}.{g}", axes, True)
    out += [
        _make("SMC_CF_OMEGA", "control", "smc.command_filter.omega_n_radps", True),
        _make("SMC_CF_ZETA", "control", "smc.command_filter.zeta", True),
    ]
    return out


def _autopilot() -> list[ParamDef]:
    a = "autopilot"
    return [
        _make("MIS_TAKEOFF_ALT", a, "flight.takeoff_alt_m", True, doc="takeoff altitude"),
        _make("MPC_XY_VEL_MAX", a, "flight.max_speed_xy_mps", True, doc="max horizontal speed"),
        _make("MPC_Z_VEL_MAX_UP", a, "flight.max_speed_up_mps", True, doc="max climb speed"),
        _make("MPC_Z_VEL_MAX_DN", a, "flight.max_speed_down_mps", True, doc="max descent speed"),
        _make("MPC_ACC_HOR", a, "flight.max_accel_xy_mps2", True, doc="horizontal acceleration"),
        _make("MPC_ACC_UP_MAX", a, "flight.max_accel_up_mps2", True, doc="upward acceleration"),
        _make("MPC_LAND_SPEED", a, "flight.land_speed_mps", True, doc="landing descent speed"),
        _make("LNDMC_TRIG_TIME", a, "flight.land_detect_time_s", True, doc="land detector time"),
        _make(
            "LNDMC_Z_VEL_MAX",
            a,
            "flight.land_detect_speed_mps",
            True,
            doc="land detector: max vertical speed",
            unit="m/s",
        ),
        _make("QS_LND_THR_FRAC", a, "flight.land_detect_thrust_frac", True),
        _make("QS_GROUND_ALT", a, "flight.ground_alt_m", True),
        _make("RTL_RETURN_ALT", a, "flight.rtl_return_alt_m", True, doc="RTL return altitude"),
        _make("QS_LOOP_RATE", a, "loop.rate_hz", False, doc="control loop rate", reboot=True),
        _make("QS_SENS_TOUT", a, "loop.sensor_timeout_s", True),
        _make("QS_EST", a, "estimator.name", False, doc="estimator"),
        _make("QS_CTRL", a, "controller.name", False, doc="controller"),
        _make("QS_SR_HB_HZ", a, "streams.heartbeat_hz", True, doc="HEARTBEAT rate"),
        _make("QS_SR_LPOS_HZ", a, "streams.local_position_hz", True, doc="LOCAL_POSITION_NED rate"),
        _make("QS_SR_ATT_HZ", a, "streams.attitude_hz", True, doc="ATTITUDE rate"),
        _make("COM_DL_LOSS_T", a, "failsafe.gcs_loss_timeout_s", True),
        _make("NAV_DLL_ACT", a, "failsafe.gcs_loss_action", True),
        _make("COM_FAIL_ACT_T", a, "failsafe.action_delay_s", True),
        _make("COM_OF_LOSS_T", a, "failsafe.offboard_loss_timeout_s", True),
        _make("COM_OBL_RC_ACT", a, "failsafe.offboard_loss_action", True),
        _make("QS_OBL_LAND_T", a, "failsafe.offboard_loss_land_s", True),
        _make("GF_ACTION", a, "geofence.action", True),
        _make("GF_MAX_HOR_DIST", a, "geofence.max_hor_dist_m", True),
        _make("GF_MAX_VER_DIST", a, "geofence.max_ver_dist_m", True),
        _make("MPC_XY_CRUISE", a, "mission.cruise_speed_mps", True),
        _make("NAV_ACC_RAD", a, "mission.acceptance_radius_m", True),
        _make("QS_MIS_ALT_MIN", a, "mission.min_alt_m", True),
        _make("QS_MIS_MAX_ITEMS", a, "mission.max_items", True),
    ]


def _control_misc() -> list[ParamDef]:
    c = "control"
    # the nominal model: changing it mid-flight would step every feed-forward term
    return [
        _make("QS_VEH_MASS", c, "vehicle.mass_kg", False),
        *_vec("QS_VEH_J", c, "vehicle.inertia_kgm2", ("X", "Y", "Z"), False, "nominal inertia"),
        _make("QS_VEH_ARM", c, "vehicle.arm_m", False),
        _make("QS_VEH_G", c, "vehicle.g_mps2", False),
        _make("QS_U1_MIN", c, "limits.thrust_min_n", True),
        # the wire's full scale (docs/wire-contract.md): never changed under a flying vehicle
        _make("QS_U1_MAX", c, "limits.thrust_max_n", False),
        _make("QS_MOM_MAX", c, "limits.moment_max", False),
        _make("QS_UAZ_MIN", c, "limits.ua_z_min_mps2", True),
        _make("MPC_TILTMAX_AIR", c, "limits.tilt_max_deg", True),
    ]


def build_table() -> tuple[ParamDef, ...]:
    table = tuple(_autopilot() + _control_misc() + _ft() + _pid() + _smc())
    names = [d.name for d in table]
    if len(set(names)) != len(names):
        raise ValueError("duplicate parameter names")
    too_long = [n for n in names if len(n) > NAME_MAX]
    if too_long:
        raise ValueError(f"parameter names longer than {NAME_MAX}: {too_long}")
    return table


TABLE: tuple[ParamDef, ...] = build_table()


# --- wire encoding ---------------------------------------------------------------------------


def encode_value(d: ParamDef, value: float) -> float:
    """Value -> param_value float: REAL32 as is, INT32 bytewise (PX4's convention)."""
    if d.mav_type == MAV_PARAM_TYPE_REAL32:
        return float(value)
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def decode_value(d: ParamDef, param_value: float, param_type: int) -> float:
    """param_value of a PARAM_SET -> the number meant.

    INT32 is read bytewise; a client that casts instead (sends 3.0 for 3) is understood too:
    the bytewise reading of a small integral float is a huge integer, never a valid value,
    while a small integer read bytewise is a denormal, never integral but 0.
    """
    if param_type != MAV_PARAM_TYPE_INT32:
        return _f32_shortest(param_value)
    (as_int,) = struct.unpack("<i", struct.pack("<f", param_value))
    if d.kind == "float":
        return float(as_int)
    if math.isfinite(param_value) and param_value == int(param_value) and abs(as_int) > 1 << 24:
        return float(param_value)
    return float(as_int)


def _f32_shortest(v: float) -> float:
    """A float32 from the wire as the shortest decimal that reads back to it (0.1, not
    0.10000000149), so saved files and comparisons see what the user typed."""
    if not math.isfinite(v):
        return v
    for digits in range(6, 10):
        s = float(f"{v:.{digits}g}")
        if struct.pack("<f", s) == struct.pack("<f", v):
            return s
    return v


# --- docs ------------------------------------------------------------------------------------


def _fmt(v: float) -> str:
    return f"{v:g}"


def range_text(d: ParamDef) -> str:
    if d.kind == "bool":
        return "0, 1"
    if d.choices:
        if isinstance(d.choices[0], str):
            return ", ".join(f"{i} {c}" for i, c in enumerate(d.choices))
        return ", ".join(str(c) for c in d.choices)
    lo = "-inf" if d.min is None else _fmt(d.min)
    hi = "inf" if d.max is None else _fmt(d.max)
    return f"{'(' if d.exclusive_min else '['}{lo}, {hi}{']' if d.max is not None else ')'}"


def markdown_table(table: tuple[ParamDef, ...] = TABLE) -> str:
    """The table of docs/parameters.md (a test checks the docs contain it)."""
    rows = [
        "| name | meaning | unit | default | range | type | in flight | field |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for d in table:
        flight = "restart" if d.reboot else ("yes" if d.in_flight else "no")
        typ = "REAL32" if d.kind == "float" else "INT32"
        rows.append(
            f"| `{d.name}` | {d.doc} | {d.unit} | {_fmt(d.default)} | {range_text(d)} | {typ} "
            f"| {flight} | `{d.key}` |"
        )
    return "\n".join(rows)


if __name__ == "__main__":
    print(markdown_table())
