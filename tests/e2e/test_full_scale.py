"""One source for the limits, through the processes: a vehicle with a 10.8 N limit gets up to
10.8 N (not 9 N) when the autopilot's limit says 10.8 N too, and a pair whose full scales
differ is refused by the plant with a message naming both values."""

from __future__ import annotations

import pytest

from experiments.sil import run_scenario_sil

pytestmark = pytest.mark.e2e

# the heavy vehicle (0.96 kg, 10.8 N) asked to climb 4 m at once: the thrust saturates
CLIMB = """
name = "climb_heavy"
duration_s = 2.0
vehicle = "heavy"
[initial]
position_m = [0.0, 0.0, 0.0]
[uncertainty]
enabled = false
[disturbance]
model = "off"
[reference]
trajectory = "hover"
params = { position_m = [0.0, 0.0, 4.0], duration_s = 2.0 }
"""


def test_a_raised_thrust_limit_reaches_the_plant(tmp_path):
    sc = tmp_path / "climb_heavy.toml"
    sc.write_text(CLIMB)
    run, m = run_scenario_sil(str(sc), controller="pid", rate_hz=250.0, timeout_s=120.0)
    assert m["max_applied_thrust_n"] == pytest.approx(10.8, abs=1e-6)  # float32 on the wire
    assert m["thrust_saturated_fraction"] > 0.1  # it sat at the 10.8 N limit, not at 9 N
    assert "vehicle heavy" in run.plant_output


def test_a_mismatched_pair_is_refused_with_a_clear_message(tmp_path):
    sc = tmp_path / "climb_heavy.toml"
    sc.write_text(CLIMB)
    with pytest.raises(RuntimeError) as e:
        # the autopilot left at the paper vehicle's 9 N / 8 while the vehicle says 10.8 N
        run_scenario_sil(str(sc), controller="pid", rate_hz=250.0, limits=(9.0, 8.0),
                         timeout_s=60.0)  # fmt: skip
    text = str(e.value)
    assert "simplant exited 2" in text
    assert "full-scale thrust mismatch" in text and "THR_FULL_N = 9 N" in text
    assert "10.8 N" in text and "QS_U1_MAX" in text
