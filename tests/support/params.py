"""Autopilot parameter files for tests that fly the `hover` scenario."""

from __future__ import annotations

from pathlib import Path

# The hover scenario's sensors are quieter than the estimator's defaults assume; a user
# configures the filter for the sensors they fly, and so do the tests.
EKF_FOR_HOVER = """[ekf]
accel_noise_mps2_rthz = 0.05
baro_noise_m = 0.05
gps_pos_noise_min_m = 0.1
gps_alt_noise_min_m = 0.15
"""


def write_params(tmp_path: Path, sections: dict[str, dict] | None = None) -> str:
    """ap.toml (+ ekf.toml beside it) in tmp_path: the hover EKF and the given tables."""
    (tmp_path / "ekf.toml").write_text(EKF_FOR_HOVER)
    lines = ["[estimator]", 'params = "ekf.toml"']
    for sec, kv in (sections or {}).items():
        lines.append(f"[{sec}]")
        lines += [f"{k} = {v}" for k, v in kv.items()]
    p = tmp_path / "ap.toml"
    p.write_text("\n".join(lines) + "\n")
    return str(p)
