"""Estimator parameters: one dataclass per estimator, defaults in one place, units in names.

Loaded from TOML with `quadsil.tomlconfig` (`load_params(path)`); `estimator.toml` beside this
file holds the defaults and is tested to agree with these dataclasses.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from quadsil.frames import GeoOrigin
from quadsil.tomlconfig import load, spec

DEFAULTS_FILE = Path(__file__).with_name("estimator.toml")


@dataclass(frozen=True)
class OriginParams:
    """Local origin: `first_fix` (as PX4: the first valid 3D GPS fix) or `configured`."""

    mode: str = field(
        default="first_fix",
        metadata=spec(doc="local origin", choices=("first_fix", "configured")),
    )
    lat_deg: float = field(
        default=47.397742,
        metadata=spec(doc="origin latitude (mode configured)", min=-90.0, max=90.0, unit="deg"),
    )
    lon_deg: float = field(
        default=8.545594, metadata=spec(doc="origin longitude", min=-180.0, max=180.0, unit="deg")
    )
    alt_m: float = field(
        default=488.0, metadata=spec(doc="origin altitude", min=-500.0, max=9000.0, unit="m AMSL")
    )

    def configured(self) -> GeoOrigin | None:
        if self.mode != "configured":
            return None
        return GeoOrigin(self.lat_deg, self.lon_deg, self.alt_m)


@dataclass(frozen=True)
class HealthParams:
    """When an estimate stops being trustworthy (`EstimatorHealth.valid` false)."""

    imu_timeout_s: float = field(
        default=0.1,
        metadata=spec(
            doc="no IMU sample for longer (measurement time): invalid",
            min=0.0,
            unit="s",
            exclusive_min=True,
        ),
    )
    gps_timeout_s: float = field(
        default=1.0,
        metadata=spec(
            doc="no GPS fix for longer: invalid (ekf)", min=0.0, unit="s", exclusive_min=True
        ),
    )
    odometry_timeout_s: float = field(
        default=0.2,
        metadata=spec(
            doc="no ODOMETRY for longer: invalid (mocap)", min=0.0, unit="s", exclusive_min=True
        ),
    )
    truth_timeout_s: float = field(
        default=0.1,
        metadata=spec(
            doc="no HIL_STATE_QUATERNION for longer: invalid (truth)",
            min=0.0,
            unit="s",
            exclusive_min=True,
        ),
    )
    gate_fail_s: float = field(
        default=1.0,
        metadata=spec(
            min=0.0,
            unit="s",
            exclusive_min=True,
            doc="innovations beyond their gate longer: invalid, reset",
        ),
    )
    invalid_hold_s: float = field(
        default=1.0,
        metadata=spec(min=0.0, unit="s", doc="invalid at least this long after a reset or IMU gap"),
    )
    max_position_std_m: float = field(
        default=5.0, metadata=spec(doc="position 1-sigma above this: invalid", min=0.0, unit="m")
    )
    max_velocity_std_mps: float = field(
        default=2.0, metadata=spec(doc="velocity 1-sigma above this: invalid", min=0.0, unit="m/s")
    )
    max_tilt_error_rad: float = field(
        default=0.3,
        metadata=spec(min=0.0, unit="rad", doc="filtered tilt disagreement above this: invalid"),
    )


@dataclass(frozen=True)
class EkfParams:
    """The sensor-based estimator: attitude filter + Kalman filter on position/velocity."""

    # attitude (complementary filter on SO(3), Mahony-type, GPS-aided tilt)
    initial_attitude: str = field(
        default="sensors",
        metadata=spec(
            choices=("sensors", "truth"),
            doc="align on accel+mag at rest (sensors), or take the first HIL_STATE_QUATERNION "
            "(truth: experiments that start in the air, like the paper's, where a falling "
            "vehicle gives the accelerometer nothing to align on); sensors only afterwards",
        ),
    )
    initial_position: str = field(
        default="gps",
        metadata=spec(
            choices=("gps", "truth"),
            doc="start position/velocity at the first GPS fix (gps, its 0.3 m noise and all), or "
            "at the first HIL_STATE_QUATERNION's (truth: the paper's known xi_0); GPS afterwards",
        ),
    )
    att_kp: float = field(
        default=0.6, metadata=spec(doc="tilt correction gain", min=0.0, unit="rad/s per rad")
    )
    att_ki: float = field(
        default=0.09, metadata=spec(doc="gyro bias learning gain", min=0.0, unit="rad/s^2 per rad")
    )
    mag_kp: float = field(
        default=0.4, metadata=spec(doc="heading correction gain", min=0.0, unit="rad/s per rad")
    )
    align_time_s: float = field(
        default=2.0, metadata=spec(doc="fast alignment after the first attitude", min=0.0, unit="s")
    )
    align_gain_factor: float = field(
        default=8.0, metadata=spec(doc="gain multiplier during the fast alignment", min=1.0)
    )
    gyro_bias_max_radps: float = field(
        default=0.1, metadata=spec(doc="gyro bias estimate limit", min=0.0, unit="rad/s")
    )
    mag_declination_deg: float = field(
        default=4.09,
        metadata=spec(min=-180.0, max=180.0, unit="deg", doc="atan2(E, N) of the field; plant's"),
    )
    gps_tilt_window_s: float = field(
        default=0.5, metadata=spec(min=0.05, unit="s", doc="GPS dv window for tilt aiding")
    )
    accel_gravity_gate_mps2: float = field(
        default=1.0,
        metadata=spec(
            min=0.0, unit="m/s^2", doc="without GPS, accel is gravity if abs(norm(f) - g) < this"
        ),
    )
    # position/velocity Kalman filter (states per axis: p, v, accel bias, [baro offset])
    accel_noise_mps2_rthz: float = field(
        default=0.005,
        metadata=spec(
            doc="velocity process noise (accel + tilt errors)", min=0.0, unit="m/s^2/rtHz"
        ),
    )
    accel_noise_per_accel_rthz: float = field(
        default=0.05,
        metadata=spec(
            doc="velocity process noise added per m/s^2 of estimated acceleration (the tilt "
            "errors of manoeuvres leak g x error into it)",
            min=0.0,
            unit="1/rtHz",
        ),
    )
    accel_bias_noise_mps3_rthz: float = field(
        default=0.001,
        metadata=spec(doc="accelerometer bias random walk", min=0.0, unit="m/s^3/rtHz"),
    )
    accel_bias_init_std_mps2: float = field(
        default=0.2, metadata=spec(doc="initial accelerometer bias 1-sigma", min=0.0, unit="m/s^2")
    )
    baro_offset_noise_m_rts: float = field(
        default=0.002, metadata=spec(doc="baro offset random walk", min=0.0, unit="m/rts")
    )
    gps_pos_noise_min_m: float = field(
        default=0.3, metadata=spec(doc="floor on the reported eph", min=0.01, unit="m")
    )
    gps_alt_noise_min_m: float = field(
        default=0.5, metadata=spec(doc="floor on the reported epv", min=0.01, unit="m")
    )
    gps_vel_noise_mps: float = field(
        default=0.05, metadata=spec(doc="GPS velocity 1-sigma per axis", min=0.01, unit="m/s")
    )
    gps_delay_s: float = field(
        default=0.0,
        metadata=spec(doc="a fix describes time_usec - delay", min=0.0, max=0.5, unit="s"),
    )
    baro_noise_m: float = field(
        default=0.15, metadata=spec(doc="baro altitude 1-sigma after averaging", min=0.01, unit="m")
    )
    baro_fusion_hz: float = field(
        default=50.0,
        metadata=spec(doc="baro samples averaged, fused at this rate", min=1.0, unit="Hz"),
    )
    gps_pos_gate_sigma: float = field(
        default=5.0, metadata=spec(doc="GPS position/altitude innovation gate", min=1.0)
    )
    gps_vel_gate_sigma: float = field(
        default=5.0, metadata=spec(doc="GPS velocity innovation gate", min=1.0)
    )
    baro_gate_sigma: float = field(default=5.0, metadata=spec(doc="baro innovation gate", min=1.0))


@dataclass(frozen=True)
class MocapParams:
    """Motion capture (ODOMETRY) + IMU."""

    pos_noise_m: float = field(
        default=0.005, metadata=spec(doc="ODOMETRY position 1-sigma", min=1e-4, unit="m")
    )
    att_kp: float = field(
        default=5.0,
        metadata=spec(doc="pull toward the ODOMETRY attitude", min=0.0, unit="rad/s per rad"),
    )
    att_ki: float = field(
        default=0.5, metadata=spec(doc="gyro bias learning gain", min=0.0, unit="rad/s^2 per rad")
    )
    accel_noise_mps2_rthz: float = field(
        default=0.5, metadata=spec(doc="velocity process noise", min=0.0, unit="m/s^2/rtHz")
    )
    accel_bias_noise_mps3_rthz: float = field(
        default=0.01,
        metadata=spec(doc="accelerometer bias random walk", min=0.0, unit="m/s^3/rtHz"),
    )
    pos_gate_sigma: float = field(
        default=10.0, metadata=spec(doc="ODOMETRY position innovation gate", min=1.0)
    )
    gyro_bias_max_radps: float = field(
        default=0.1, metadata=spec(doc="gyro bias estimate limit", min=0.0, unit="rad/s")
    )
    output_tau_s: float = field(
        default=0.25,
        metadata=spec(
            doc="mocap's output predictor time constant, velocity and position (EKF2's 0.25; "
            "[output] tau_vel_s/tau_pos_s are ekf's: mocap's corrections are mm, and a longer "
            "tau only lags its 100+ Hz fixes)",
            min=0.001,
            max=10.0,
            unit="s",
        ),
    )


@dataclass(frozen=True)
class OutputParams:
    """What the controller sees (ekf and mocap): the output predictor and the gyro low-pass
    (`output.py`; PX4's EKF2_TAU_VEL, EKF2_TAU_POS, IMU_GYRO_CUTOFF)."""

    predictor: bool = field(
        default=True,
        metadata=spec(
            doc="feed the controller the output predictor (false: the filter's state, which "
            "steps at every fusion)"
        ),
    )
    tau_vel_s: float = field(
        default=0.4,
        metadata=spec(
            doc="ekf: time constant spreading the velocity corrections (EKF2_TAU_VEL)",
            min=0.001,
            max=10.0,
            unit="s",
        ),
    )
    tau_pos_s: float = field(
        default=0.4,
        metadata=spec(
            doc="ekf: time constant spreading the position corrections (EKF2_TAU_POS)",
            min=0.001,
            max=10.0,
            unit="s",
        ),
    )
    gyro_cutoff_hz: float = field(
        default=40.0,
        metadata=spec(
            doc="2nd-order Butterworth on the controller's body rates, 0 = off (IMU_GYRO_CUTOFF)",
            min=0.0,
            unit="Hz",
        ),
    )


@dataclass(frozen=True)
class EstimatorParams:
    """Top level of estimator.toml."""

    name: str = field(
        default="ekf", metadata=spec(doc="estimator", choices=("ekf", "mocap", "truth"))
    )
    origin: OriginParams = field(default_factory=OriginParams)
    health: HealthParams = field(default_factory=HealthParams)
    ekf: EkfParams = field(default_factory=EkfParams)
    mocap: MocapParams = field(default_factory=MocapParams)
    output: OutputParams = field(default_factory=OutputParams)


def load_params(path: str | Path | None = None) -> EstimatorParams:
    """Parameters from a TOML file (defaults for what it leaves out); None -> the defaults."""
    return EstimatorParams() if path is None else load(EstimatorParams, path)


def markdown_table() -> str:
    """The parameter table of docs/estimation.md (a test checks the docs contain it)."""
    import dataclasses

    rows = ["| key | default | unit | meaning |", "| --- | --- | --- | --- |"]

    def walk(cls, obj, prefix: str) -> None:
        for f in dataclasses.fields(cls):
            v = getattr(obj, f.name)
            key = f"{prefix}{f.name}"
            if dataclasses.is_dataclass(v):
                walk(type(v), v, f"{key}.")
                continue
            meta = f.metadata or {}
            doc = meta.get("doc", "")
            if meta.get("choices"):
                doc = (doc + ": " if doc else "") + "one of " + ", ".join(meta["choices"])
            rows.append(f"| `{key}` | {v!r} | {meta.get('unit', '')} | {doc} |")

    walk(EstimatorParams, EstimatorParams(), "")
    return "\n".join(rows)
