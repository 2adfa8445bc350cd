"""A scenario file flies the same in one process (experiments.run's loop) and through the
processes (experiments.sil): its vehicle, disturbances and [reference] reach both sides.
Ground truth on the wire, so the only difference is HIL_STATE_QUATERNION's quantisation
(position in degE7 = 1.1 cm, velocity in cm/s)."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.closed_loop import run_scenario
from experiments.metrics import compute_metrics
from experiments.sil import run_scenario_sil

pytestmark = pytest.mark.e2e


def test_step_to_hover_matches_through_the_processes():
    rate, dur = 250.0, 8.0
    res = run_scenario("ft", scenario="step_hover", rate_hz=rate, duration_s=dur)
    one = compute_metrics(res, res.meta["thrust_max_n"], res.meta["moment_max"])
    run, sil = run_scenario_sil("step_hover", controller="ft", rate_hz=rate, duration_s=dur,
                                timeout_s=200.0)  # fmt: skip
    assert not one["diverged"] and not sil["diverged"]
    # the step is flown by both: the same transient, to a few cm (the wire's quantisation)
    assert sil["rms_position_error_m"] == pytest.approx(one["rms_position_error_m"], abs=0.02)
    assert sil["max_tilt_deg"] == pytest.approx(one["max_tilt_deg"], abs=2.0)
    # and the trajectories coincide along the way
    t = run.t
    k = np.searchsorted(res.t_s, t[(t > 0.5) & (t < dur - 0.5)])
    d = np.linalg.norm(res.position_m[k] - run.position[(t > 0.5) & (t < dur - 0.5)], axis=1)
    assert float(np.max(d)) < 0.05
