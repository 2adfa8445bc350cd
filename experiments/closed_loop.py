"""In-process closed loop: a controller on simplant's TRUE state (no sensors), one process.

    res = run_scenario("ft")                      # the paper's scenario at 1 kHz
    save_npz(res, "results/paper/ft.npz")

Per period k: the plant state at t_k and the reference at t_k go into the controller; its
commanded inputs are held over [t_k, t_k + dt] (the plant saturates them). Row k of every
logged array belongs to t_k.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.control import make_controller
from autopilot.control.base import Controller
from autopilot.control.params import ControlParams, load_params
from autopilot.trajectory import make_trajectory
from autopilot.types import VehicleState
from simplant.config import ConfigError, Scenario, VehicleParams, load_scenario, vehicle_for
from simplant.plant import Plant

DIVERGED_ERROR_M = 1.0  # a run whose position error exceeds this after t = 5 s has failed
ABORT_ERROR_M = 1.0e3  # stop integrating past this (or on a non-finite state)


@dataclass
class RunResult:
    """Time series of one closed-loop run (numpy arrays, rows = control periods)."""

    name: str
    dt_s: float
    t_s: np.ndarray
    position_m: np.ndarray
    velocity_mps: np.ndarray
    euler_rad: np.ndarray
    euler_rate_radps: np.ndarray
    ref_position_m: np.ndarray
    ref_velocity_mps: np.ndarray
    ref_yaw_rad: np.ndarray
    u_commanded: np.ndarray
    u_applied: np.ndarray
    lumped_t_mps2: np.ndarray  # true D_t + Delta(xi) at t_k
    lumped_tau_radps2: np.ndarray  # true D_tau + Delta(eta) at t_k
    internals: dict[str, np.ndarray] = field(default_factory=dict)
    aborted: bool = False
    wall_s: float = 0.0
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def position_error_m(self) -> np.ndarray:
        return np.linalg.norm(self.position_m - self.ref_position_m, axis=1)


def run_closed_loop(
    controller: Controller,
    plant: Plant,
    trajectory: Any,
    duration_s: float,
    dt_s: float = 0.001,
    name: str | None = None,
    record_internals: bool = True,
) -> RunResult:
    """Close the loop for duration_s at period dt_s (plant and controller both reset first).
    `record_internals=False` skips the controller's internals (searches and sweeps: a third
    of the cost of a finite-time run; the observer and attitude-error metrics need them)."""
    controller.reset()
    plant.reset()
    n = round(duration_s / dt_s)
    cols: dict[str, list] = {
        k: []
        for k in (
            "t",
            "p",
            "v",
            "eta",
            "etad",
            "rp",
            "rv",
            "ryaw",
            "uc",
            "ua",
            "lt",
            "ltau",
        )
    }
    internals: dict[str, list] = {}
    st = plant.state
    aborted = False
    wall0 = time.perf_counter()
    upd = controller.update
    sample = trajectory.sample
    for k in range(n):
        t = k * dt_s
        ref = sample(t)
        vs = VehicleState(
            st.position_m, st.velocity_mps, st.euler_rad, st.euler_rate_radps, st.body_rate_radps
        )
        out = upd(t, vs, ref, dt_s)
        cols["t"].append(t)
        cols["p"].append(st.position_m)
        cols["v"].append(st.velocity_mps)
        cols["eta"].append(st.euler_rad)
        cols["etad"].append(st.euler_rate_radps)
        cols["rp"].append(ref.position_m)
        cols["rv"].append(ref.velocity_mps)
        cols["ryaw"].append(ref.yaw_rad)
        cols["uc"].append(out.u_commanded)
        cols["ua"].append(out.u_applied)
        cols["lt"].append(st.lumped_force_mps2)
        cols["ltau"].append(st.lumped_torque_radps2)
        if record_internals:
            for key, val in out.internals.items():
                internals.setdefault(key, []).append(val)
        st = plant.step(out.u_commanded, dt_s)
        p = st.position_m
        if not all(math.isfinite(c) for c in p) or math.dist(p, ref.position_m) > ABORT_ERROR_M:
            aborted = True
            break
    wall = time.perf_counter() - wall0
    a = {k: np.asarray(v, dtype=float) for k, v in cols.items()}
    return RunResult(
        name=name or getattr(controller, "name", "controller"),
        dt_s=dt_s,
        t_s=a["t"],
        position_m=a["p"],
        velocity_mps=a["v"],
        euler_rad=a["eta"],
        euler_rate_radps=a["etad"],
        ref_position_m=a["rp"],
        ref_velocity_mps=a["rv"],
        ref_yaw_rad=a["ryaw"],
        u_commanded=a["uc"],
        u_applied=a["ua"],
        lumped_t_mps2=a["lt"],
        lumped_tau_radps2=a["ltau"],
        internals={k: np.asarray(v, dtype=float) for k, v in internals.items()},
        aborted=aborted,
        wall_s=wall,
        meta={"duration_s": duration_s},
    )


def scenario_reference(sc: Scenario, source: str = "<scenario>") -> Any:
    """The scenario's [reference] as a trajectory of the autopilot's library; a bad name or
    parameter raises ConfigError('file: reference.<key>: problem')."""
    ref = sc.reference
    try:
        return make_trajectory(ref.trajectory, **dict(ref.params))
    except ValueError as e:
        raise ConfigError(source, "reference.trajectory", str(e)) from None
    except TypeError as e:
        raise ConfigError(source, "reference.params", str(e)) from None


def operator_limits(params: ControlParams, veh: VehicleParams) -> ControlParams:
    """The controller's limits set to the vehicle's, as an operator sets QS_U1_MAX and
    QS_MOM_MAX to the airframe (the nominal model is NOT taken from the plant)."""
    lim = dataclasses.replace(
        params.limits, thrust_max_n=veh.thrust_max_n, moment_max=veh.moment_max
    )
    return dataclasses.replace(params, limits=lim)


def run_scenario(
    controller: str = "ft",
    scenario: str | Path | None = None,
    vehicle: str | Path | None = None,
    trajectory: str | None = None,
    duration_s: float | None = None,
    rate_hz: float = 1000.0,
    params: ControlParams | None = None,
    params_path: str | Path | None = None,
    seed: int = 0,
    ideal: bool = False,
    mass_kg: float | None = None,
    name: str | None = None,
    trajectory_params: dict[str, Any] | None = None,
    scenario_obj: Scenario | None = None,
    vehicle_obj: VehicleParams | None = None,
    physics_rate_hz: float | None = None,
    record_internals: bool = True,
) -> RunResult:
    """One run from files: scenario/vehicle as simplant reads them (None = the paper's; the
    scenario's `vehicle` key when `vehicle` is None), the controller by name with gains from
    `params` / `params_path` (None = gains.toml) and its limits set to the vehicle's
    (`operator_limits`), the reference from the scenario's [reference] unless `trajectory`
    names one. `mass_kg` overrides the PLANT's mass only (the controller keeps its nominal
    model). `scenario_obj` / `vehicle_obj`: already built ones (sweeps), instead of files.
    `physics_rate_hz`: the plant's RK4 rate (None: the scenario's)."""
    sc = scenario_obj if scenario_obj is not None else load_scenario(scenario)
    veh = vehicle_obj if vehicle_obj is not None else vehicle_for(sc, vehicle, scenario or "")
    if mass_kg is not None:
        veh = dataclasses.replace(veh, mass_kg=float(mass_kg))
    plant = Plant(veh, sc, seed=seed, ideal=ideal, physics_rate_hz=physics_rate_hz)
    base = params if params is not None else load_params(params_path)
    ctrl = make_controller(controller, params=operator_limits(base, veh))
    if trajectory is None:
        traj = scenario_reference(sc, str(scenario or sc.name))
        traj_name = sc.reference.trajectory
    else:
        traj = make_trajectory(trajectory, **(trajectory_params or {}))
        traj_name = trajectory
    dur = sc.duration_s if duration_s is None else duration_s
    res = run_closed_loop(
        ctrl, plant, traj, dur, 1.0 / rate_hz, name=name or controller,
        record_internals=record_internals,
    )  # fmt: skip
    res.meta.update(
        {
            "controller": controller,
            "scenario": sc.name,
            "vehicle": veh.name,
            "plant_mass_kg": veh.mass_kg,
            "thrust_max_n": veh.thrust_max_n,
            "moment_max": veh.moment_max,
            "tilt_max_deg": base.limits.tilt_max_deg,  # the commanded-tilt limit flown
            "trajectory": traj_name,
            "rate_hz": rate_hz,
            "seed": seed,
            "ideal": ideal,
        }
    )
    return res


def save_npz(res: RunResult, path: str | Path) -> Path:
    """All arrays of a run in one .npz (internals as 'int_<name>')."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    arrays = {
        f.name: getattr(res, f.name)
        for f in dataclasses.fields(res)
        if isinstance(getattr(res, f.name), np.ndarray)
    }
    arrays.update({f"int_{k}": v for k, v in res.internals.items()})
    np.savez_compressed(p, **arrays)
    return p
