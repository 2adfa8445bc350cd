"""PX4 offboard on simplant, lockstep: the paper's reference flown by PX4's own controllers.

The paper's xi_d(t) = (sin t, cos t, -0.3 t) (ENU) is flown from 7 m up (PX4 takes off from
the ground first: z_d = 7 - 0.3 t, down to 1 m at t = 20 s), streamed as position + velocity
+ acceleration setpoints (SET_POSITION_TARGET_LOCAL_NED) on PX4's API link, one per
LOCAL_POSITION_NED and evaluated at PX4's clock (the simulation's: lockstep), so the
reference runs in simulated time however fast the stack runs.

The figures (the paper's metric windows: RMS over [5, 20] s) are printed; the bounds are
generous: the 1 m circle at 1 rad/s needs 1 m/s^2 (6 deg of tilt), well inside this vehicle's
15 deg, so a working stack tracks it to decimetres (PX4's local origin alone is one noisy GPS
fix, ~0.2 m), while a frame or sign error would leave it metres off or crash it.
"""

from __future__ import annotations

import math

import pytest

from experiments.px4_offboard import Setpoint, fly_reference, take_off
from groundstation.sitl_px4 import Px4Sitl, Px4SitlConfig
from tests.e2e.test_px4_simplant import Truth
from tests.peers import INSTANCES, require_px4
from tests.px4_client import Px4Client

pytestmark = [pytest.mark.e2e, pytest.mark.slow, pytest.mark.timeout(240)]

INSTANCE = INSTANCES["px4_simplant_offboard"]
Z0_M = 7.0
DURATION_S = 20.0


def reference_ned(t: float) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    """The paper's reference at t (s) from Z0_M up: NED position, velocity, acceleration."""
    s, c = math.sin(t), math.cos(t)
    return (c, s, -(Z0_M - 0.3 * t)), (-s, c, 0.3), (-c, -s, 0.0)


@pytest.fixture(scope="module")
def offboard(tmp_path_factory):
    peers = require_px4()
    log_dir = tmp_path_factory.mktemp("px4_offboard")
    # Paced at 1x: the setpoints come from this wall-clock client, and unpaced on a busy
    # machine they aged by its delay times the speed factor (max error 1.44 m at load 5 in
    # session 5, 0.72 m RMS with two workers in session 4); at 1x the age is the client's
    # latency, as for a companion computer (make compare flies PX4 so too).
    cfg = Px4SitlConfig(instance=INSTANCE, log_dir=log_dir, peers=peers, speed_factor="1", seed=2,
                        params={"MIS_TAKEOFF_ALT": str(Z0_M)})  # fmt: skip
    with Px4Sitl(cfg) as sitl:
        sitl.wait_ready(60.0)
        c = Px4Client(cfg.api_url)
        try:
            take_off(c)
            run = fly_reference(c, lambda tau: Setpoint(*reference_ned(tau)), DURATION_S)
            c.set_mode("LAND")
        finally:
            c.close()
    flown = run.flown
    truth = Truth(log_dir / "plant.csv")
    err, tilt = [], []
    for t, tau in flown:
        r = truth.at(t)
        if r is None:
            continue
        ref = reference_ned(tau)[0]
        err.append((tau, math.dist(Truth.ned(r), ref)))
        tilt.append(math.degrees(math.acos(math.cos(r["phi_rad"]) * math.cos(r["theta_rad"]))))
    return {"err": err, "tilt": tilt, "plant_log": (log_dir / "simplant.log").read_text()}


def test_px4_tracks_the_papers_reference_offboard_in_lockstep(offboard):
    err = offboard["err"]
    window = [e for tau, e in err if 5.0 <= tau <= DURATION_S]
    assert len(window) > 100
    rms = math.sqrt(sum(e * e for e in window) / len(window))
    print(f"PX4 offboard, paper reference from {Z0_M} m, lockstep: RMS position error over "
          f"[5, 20] s {rms:.3f} m, max {max(window):.3f} m, max over the run "
          f"{max(e for _, e in err):.3f} m, max tilt {max(offboard['tilt']):.1f} deg "
          f"({len(err)} setpoints)")  # fmt: skip
    assert rms < 0.5 and max(window) < 1.0
    assert max(offboard["tilt"]) < 20.0  # MPC_TILTMAX_AIR 15 deg, plus transients
    stats = offboard["plant_log"].rsplit("simplant: stats ", 1)[1]
    assert '"resends": 0' in stats and '"rejected_motor_commands": 0' in stats
