"""PX4 flies the paper's scenario on simplant (lockstep), for `make compare`.

PX4 must boot on the ground and take off, so its plant runs `scenarios/paper_px4.toml`: the
paper's scenario (disturbances, uncertainties, sensors, home) with a ground plane 7 m below
xi_0 = (2, 1, 0) m, where the vehicle starts. PX4 takes off to xi_0 (MIS_TAKEOFF_ALT 7 m),
holds it in OFFBOARD, in calm air; at plant time `[disturbance] start_s` (30 s) the
paper's disturbances start from their own time 0 and the reference with them: from then on
the run is the paper's, from a hover at xi_0 (not a fall from rest). Taking off into the
paper's disturbances is beyond this vehicle on PX4's take-off logic (T/W 1.15, 1 m/s^2 of
vertical disturbance: measured, it lifted 1 m, sank back and sat on the ground).

The reference is given in the plant's frame (world ENU about the scenario's home); PX4 is
sent it in its own local frame through its EKF2 origin (GPS_GLOBAL_ORIGIN, PX4's map
projection), as a ground station sending global positions would: the error measured against
simplant's truth is then PX4's tracking plus its estimate's error, not a misplaced origin.
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autopilot.trajectory import make_trajectory
from experiments.px4_client import Px4Client, mavlink
from experiments.px4_offboard import Setpoint, fly_reference, local_origin, take_off
from groundstation.sitl_px4 import Px4Sitl, Px4SitlConfig
from quadsil.frames import GeoOrigin, enu_to_ned, wrap_pi
from simplant.config import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "paper_px4.toml"
DURATION_S = 20.0
# PX4 tuned for this vehicle and reference (`make compare` px4_tuned; docs/controller.md, "PX4
# in the comparison"), by hand on the calm variant, 4 candidates: its velocity loop's D acts
# on the MEASURED acceleration (PositionControl: -vel_dot * MPC_XY_VEL_D_ACC), which fights
# the acceleration feed-forward on a circle (PX4 flew it 20 % too wide, in phase: 0.24 m RMS);
# D off 0.19 m, then stiffer position and velocity loops 0.135 m (EKF2's own error vs truth
# is 0.11 m). Tried and dropped: softer yaw (MC_YAWRATE_K 0.3, MC_YAW_WEIGHT 0.2) against the
# paper's yaw disturbance: PX4 lost the heading and fell all the same.
PX4_TUNED: dict[str, str] = {"MPC_XY_VEL_D_ACC": "0", "MPC_XY_P": "1.5", "MPC_XY_VEL_P_ACC": "3.0"}
TIME_ORIGIN_S = 1.0  # simplant --px4: wire (and PX4) time of plant time 0 (PX4 reads 0 as unset)


def reference_start(start_s: float):
    """`start_at` for fly_reference: the reference's 0 at PX4 time of plant time `start_s`
    (where the scenario's disturbances start); RuntimeError when PX4 was not at xi_0 by then."""

    def start_at(t_px4_s: float) -> float:
        t0 = TIME_ORIGIN_S + start_s
        if t_px4_s > t0:
            raise RuntimeError(f"PX4 reached xi_0 only at plant time {t_px4_s - TIME_ORIGIN_S:.1f}"
                               f" s, after the disturbances started ({start_s:g} s)")  # fmt: skip
        return t0

    return start_at


def paper_setpoints(home: GeoOrigin, origin: GeoOrigin):
    """tau -> Setpoint: the paper's reference (plant frame: ENU about `home`) in PX4's local
    NED frame about its EKF2 `origin`, with velocity and acceleration feed-forward and yaw."""
    traj = make_trajectory("paper")

    def local_ned(p_enu) -> tuple[float, float, float]:
        return origin.geodetic_to_ned(*home.ned_to_geodetic(*enu_to_ned(p_enu)))

    def sp(tau: float) -> Setpoint:
        r = traj.sample(tau)
        return Setpoint(local_ned(r.position_m), enu_to_ned(r.velocity_mps),
                        enu_to_ned(r.accel_mps2), wrap_pi(math.pi / 2 - r.yaw_rad))  # fmt: skip

    return sp, local_ned


@dataclass
class Px4PaperRun:
    """The plant's log from the reference's start, time shifted to the reference's (tau = 0
    at the start), with PX4's own estimate of where it was."""

    log: dict[str, np.ndarray]
    wall_s: float
    plant_output: str
    estimate_error_rms_m: float  # PX4's LOCAL_POSITION_NED vs simplant's truth over the run
    origin_offset_m: float  # PX4's EKF2 origin from where the vehicle booted (GPS fix error)
    setpoint_rate_hz: float  # offboard setpoints sent per second of the reference
    takeoff_attempts: int = 1  # boots of the stack it took (fly_px4_paper)


def read_log(path: Path) -> dict[str, np.ndarray]:
    with path.open() as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]} if rows else {}


TAKEOFF_TRIES = 2  # PX4's take-off on this vehicle (T/W 1.15) is marginal: see fly_px4_paper


def set_params(c: Px4Client, params: dict[str, str], timeout_s: float = 10.0) -> None:
    """PARAM_SET each (float) parameter and wait for PX4's PARAM_VALUE echo of it."""
    for name, value in params.items():
        want = float(value)

        def echoed(name=name, want=want) -> bool:
            m = c.last.get("PARAM_VALUE")
            return bool(m and m.param_id == name and abs(m.param_value - want) < 1e-6)

        c.wait(echoed, timeout_s, f"PX4 to take {name}={value}",
               every=lambda name=name, want=want: c.m.mav.param_set_send(
                   c.sysid, 1, name.encode(), want, mavlink.MAV_PARAM_TYPE_REAL32),
               every_s=1.0)  # fmt: skip


class TakeoffFailed(RuntimeError):
    """PX4 armed but never reached its take-off altitude."""


def fly_px4_paper(out: Path, instance: int = 3, seed: int = 0, params: dict[str, str] | None = None,
                  peers: Path | None = None, speed_factor: str = "max",
                  scenario: Path = SCENARIO) -> Px4PaperRun:  # fmt: skip
    """PX4 (its default gains, the vehicle's px4/quad_x.params, plus `params`) through the
    paper's reference on simplant (`scenario`: a ground start below xi_0, the run proper from
    `[disturbance] start_s`); simplant's and PX4's logs in `out`. `params` are set once PX4
    holds at its take-off altitude (PARAM_SET, as an operator tunes in flight): stiffer xy
    gains on the ground wind PX4's rate integrators up against a vehicle that cannot tilt
    (simplant's ground holds the attitude) until the allocator cuts the thrust to fit the
    torques, and it never lifts off (PX4_TUNED set at boot: 3 of 4 boots).

    Should PX4 never reach its take-off altitude (it said "Takeoff detected" on the ground and
    then lowered the thrust in 3 of 4 boots with PX4_TUNED set at boot; never in ~12 boots on
    its defaults), the whole stack is booted again, once, in `out`/retry2; `takeoff_attempts`
    says so. A failure before the reference starts is not a result."""
    for attempt in range(1, TAKEOFF_TRIES + 1):
        folder = out if attempt == 1 else out / f"retry{attempt}"
        try:
            return _fly_once(folder, instance, seed, params or {}, peers, speed_factor,
                             scenario, attempt)  # fmt: skip
        except TakeoffFailed as e:
            if attempt == TAKEOFF_TRIES:
                raise
            print(f"compare: PX4 did not take off ({e}); booting it again", flush=True)
    raise AssertionError("unreachable")


def _fly_once(out: Path, instance: int, seed: int, params: dict[str, str], peers: Path | None,
              speed_factor: str, scenario: Path, attempt: int) -> Px4PaperRun:  # fmt: skip
    sc = load_scenario(scenario)
    home = GeoOrigin(sc.home.lat_deg, sc.home.lon_deg, sc.home.alt_m)
    takeoff_m = -sc.ground.height_m  # xi_0 is at z = 0, the ground below it
    out.mkdir(parents=True, exist_ok=True)
    cfg = Px4SitlConfig(instance=instance, scenario=str(scenario), seed=seed, log_dir=out,
                        peers=peers, speed_factor=speed_factor,
                        params={"MIS_TAKEOFF_ALT": f"{takeoff_m:g}"})  # fmt: skip
    t_wall = time.monotonic()
    with Px4Sitl(cfg) as sitl:
        sitl.wait_ready(90.0)
        c = Px4Client(cfg.api_url)
        try:
            try:
                take_off(c, 60.0)
            except AssertionError as e:
                raise TakeoffFailed(str(e)) from None
            set_params(c, params)  # in the air: see fly_px4_paper
            origin = local_origin(c)
            sp, local_ned = paper_setpoints(home, origin)
            x0, y0, _ = sc.initial.position_m
            hold = Setpoint(local_ned((x0, y0, 0.0)), yaw_ned_rad=sp(0.0).yaw_ned_rad)
            start = reference_start(sc.disturbance.start_s)
            run = fly_reference(c, sp, DURATION_S, hold=hold, start_at=start, start_tol_m=0.15,
                                timeout_s=120.0)  # fmt: skip
        finally:
            c.close()
    wall = time.monotonic() - t_wall
    log = read_log(out / "plant.csv")
    truth_local = _truth_in_px4_frame(log, run, local_ned)
    est_err = np.linalg.norm(np.array(run.estimate_ned_m) - truth_local, axis=1)
    keep = (log["t_s"] >= run.t0_s - 1e-9) & (log["t_s"] <= run.t0_s + DURATION_S + 1e-9)
    shifted = {k: v[keep] for k, v in log.items()}
    shifted["t_s"] = shifted["t_s"] - run.t0_s
    boot = local_ned((x0, y0, sc.ground.height_m))
    est_rms, rate = float(np.sqrt(np.mean(est_err**2))), len(run.flown) / DURATION_S
    return Px4PaperRun(shifted, wall, (out / "simplant.log").read_text(), est_rms,
                       float(np.linalg.norm(boot)), rate, attempt)  # fmt: skip


def _truth_in_px4_frame(log: dict[str, np.ndarray], run, local_ned) -> np.ndarray:
    """simplant's true position at each PX4 time of `run.flown`, in PX4's local NED frame."""
    t = log["t_s"]
    dt = float(t[1] - t[0])
    idx = np.clip(np.rint((np.array([f[0] for f in run.flown]) - t[0]) / dt).astype(int),
                  0, t.size - 1)  # fmt: skip
    return np.array([local_ned((log["x_m"][i], log["y_m"][i], log["z_m"][i])) for i in idx])
