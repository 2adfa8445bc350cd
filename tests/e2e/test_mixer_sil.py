"""quadsil's autopilot driving simplant's quad-x motors (`autopilot --mixer quad_x.toml`,
`simplant --vehicle quad_x`): the motor commands ride HIL_ACTUATOR_CONTROLS as PX4's do and
the plant takes every one; the controller hears what the motors really made (the mixer's cut
fed back to its anti-windup), so the paper's 60 deg yaw step, far beyond the motors' yaw
authority, settles within 0.15 rad by t = 2 s (0.1 deg measured; without the feedback the
yaw limit-cycles: 15 deg off over [2, 3] s here, 0 -> 2.3 -> 0.9 rad at 1 kHz on the EKF).
3 s of the calm paper scenario, 500 Hz, on truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.sil import ROOT, run_scenario_sil

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(120)]


def test_the_autopilot_flies_the_quad_x_motors_and_hears_their_saturation():
    run, _ = run_scenario_sil("paper_calm", vehicle="quad_x", controller="ft", estimator="truth",
                              rate_hz=500.0, duration_s=3.0,
                              extra_autopilot=["--mixer", str(ROOT / "simplant" / "vehicles" /
                                                               "quad_x.toml")])  # fmt: skip
    stats = run.plant_stats()
    assert stats["rejected_motor_commands"] == 0, stats  # motor commands, all in [0, 1]
    log, t = run.log, run.t
    flying = log["u1_app"] > 0.0
    assert flying.mean() > 0.8  # armed and thrusting (autostart)
    # the yaw the motors can make with 4 x 2.25 N at most (no thrust left for anything else)
    assert np.max(np.abs(log["u4_app"])) <= 4 * 2.25 * 0.05 / 2 + 1e-6
    late = (t >= 2.0) & (t <= 3.0)
    yaw_err = np.abs(log["psi_rad"][late] - math.radians(60.0))
    print(f"yaw error over [2, 3] s: max {math.degrees(yaw_err.max()):.1f} deg")
    assert yaw_err.max() < 0.15, "the yaw step did not settle (saturation not fed back?)"
