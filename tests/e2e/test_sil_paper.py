"""The paper's run through the real processes (issue 4): lockstep, plant and autopilot over UDP.

With ground truth the tracking must match the one-process result of the same controller at the
same rate: the only differences are the wire's quantisation (HIL_STATE_QUATERNION carries
position in degE7, about 1.1 cm, and velocity in cm/s) and nothing else. With the sensor-based
estimator the error is larger and is reported; it must stay bounded.
"""

from __future__ import annotations

import numpy as np
import pytest

from experiments.closed_loop import run_scenario
from experiments.metrics import compute_metrics
from experiments.sil import HERE, run_sil, tracking_metrics

pytestmark = pytest.mark.e2e


@pytest.fixture(scope="module")
def in_process() -> dict:
    return compute_metrics(run_scenario("ft", scenario="paper", rate_hz=1000.0))


def test_paper_through_the_processes_matches_in_process(in_process) -> None:
    run = run_sil(params=HERE / "paper_truth.toml", rate_hz=1000.0)
    m = tracking_metrics(run)
    print(f"\nSIL truth: {m}\nin-process: rms {in_process['rms_position_error_m']:.4f} m")
    assert len(run.t) == 20000, "one log row per 1 ms step"
    # Quantisation of ~1 cm (uniform, RMS ~0.3 cm per axis) may move the RMS by a few mm.
    assert m["rms_position_error_m"] == pytest.approx(in_process["rms_position_error_m"], abs=0.003)
    assert m["rms_position_error_m"] < 0.015  # the paper's accuracy
    assert m["settling_time_s"] == pytest.approx(in_process["settling_time_s"], abs=0.1)
    # the plant enforced the limits whatever was commanded
    assert run.log["u1_app"].max() <= 9.0 + 1e-9
    assert run.log["u1_app"].min() >= 0.0
    assert np.abs([run.log[f"u{i}_app"] for i in (2, 3, 4)]).max() <= 8.0 + 1e-9


def test_paper_on_the_sensor_estimator_is_bounded() -> None:
    run = run_sil(params=HERE / "paper_ekf.toml", rate_hz=1000.0)
    m = tracking_metrics(run)
    print(f"\nSIL ekf: {m}")
    # The estimator's stated accuracy is 0.15 m (docs/estimation.md); tracking on it cannot
    # be better than that, and must not diverge.
    assert m["rms_position_error_m"] < 0.15
    assert m["final_position_error_m"] < 0.5


def test_same_seed_same_flight() -> None:
    a = run_sil(params=HERE / "paper_ekf.toml", rate_hz=500.0, duration_s=5.0, seed=7)
    b = run_sil(params=HERE / "paper_ekf.toml", rate_hz=500.0, duration_s=5.0, seed=7)
    c = run_sil(params=HERE / "paper_ekf.toml", rate_hz=500.0, duration_s=5.0, seed=8)
    for key in a.log:
        np.testing.assert_array_equal(a.log[key], b.log[key], err_msg=key)
    # and the seed matters (sensor noise differs, so does the flight)
    assert not np.array_equal(a.log["x_m"], c.log["x_m"])
