"""The autopilot process's own parameters (loop, flight logic, estimator choice, links).

Controller gains live in the controller's own file (autopilot/control/gains.toml); this file
says which controller and which gains file to use. Defaults are sane for the paper's vehicle;
`autopilot --params FILE` overrides any subset, validated with file/key/problem errors.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from autopilot.telemetry import TelemetryConfig
from quadsil.tomlconfig import from_dict, load, spec


@dataclass(frozen=True)
class LoopParams:
    rate_hz: float = field(default=500.0, metadata=spec(min=10.0, max=4000.0, unit="Hz"))
    sensor_timeout_s: float = field(
        default=0.2, metadata=spec(min=0.005, max=5.0, unit="s", doc="no HIL_SENSOR this long")
    )


@dataclass(frozen=True)
class FlightParams:
    takeoff_alt_m: float = field(
        default=2.5, metadata=spec(min=0.3, max=100.0, unit="m", doc="MIS_TAKEOFF_ALT")
    )
    max_speed_xy_mps: float = field(default=2.0, metadata=spec(min=0.1, max=20.0, unit="m/s"))
    max_speed_up_mps: float = field(default=1.0, metadata=spec(min=0.1, max=10.0, unit="m/s"))
    max_speed_down_mps: float = field(default=1.0, metadata=spec(min=0.1, max=10.0, unit="m/s"))
    max_accel_xy_mps2: float = field(default=1.0, metadata=spec(min=0.1, max=20.0, unit="m/s^2"))
    # The paper's vehicle has only 9 - 7.85 N = 1.44 m/s^2 of upward authority: ask for half.
    max_accel_up_mps2: float = field(default=0.7, metadata=spec(min=0.05, max=20.0, unit="m/s^2"))
    land_speed_mps: float = field(default=0.5, metadata=spec(min=0.1, max=3.0, unit="m/s"))
    land_detect_time_s: float = field(default=1.0, metadata=spec(min=0.1, max=10.0, unit="s"))
    land_detect_speed_mps: float = field(default=0.15, metadata=spec(min=0.01, max=2.0))
    land_detect_thrust_frac: float = field(
        default=0.8, metadata=spec(min=0.1, max=1.0, doc="u1 below this times m g: ground holds")
    )
    ground_alt_m: float = field(
        default=0.3, metadata=spec(min=0.0, max=5.0, unit="m", doc="below: counts as on ground")
    )
    autostart_trajectory: str = field(
        default="",
        metadata=spec(doc="experiments: arm at boot and fly this trajectory in absolute frame"),
    )


@dataclass(frozen=True)
class EstimatorChoice:
    name: str = field(default="ekf", metadata=spec(choices=("ekf", "mocap", "truth")))
    params: str = field(
        default="", metadata=spec(doc="estimator TOML file (noise, origin...); empty = defaults")
    )


@dataclass(frozen=True)
class ControllerChoice:
    name: str = field(default="ft", metadata=spec(choices=("ft", "pid", "smc")))
    params: str = field(default="", metadata=spec(doc="gains TOML file; empty = defaults"))


@dataclass(frozen=True)
class StreamParams:
    heartbeat_hz: float = field(default=1.0, metadata=spec(min=0.1, max=50.0, unit="Hz"))
    local_position_hz: float = field(default=30.0, metadata=spec(min=0.0, max=500.0, unit="Hz"))
    attitude_hz: float = field(default=50.0, metadata=spec(min=0.0, max=500.0, unit="Hz"))


@dataclass(frozen=True)
class AutopilotParams:
    loop: LoopParams = field(default_factory=LoopParams)
    flight: FlightParams = field(default_factory=FlightParams)
    estimator: EstimatorChoice = field(default_factory=EstimatorChoice)
    controller: ControllerChoice = field(default_factory=ControllerChoice)
    streams: StreamParams = field(default_factory=StreamParams)
    telemetry: TelemetryConfig = field(default_factory=TelemetryConfig)


def load_params(path: str | Path | None) -> AutopilotParams:
    """The packaged defaults, overridden by `path` if given."""
    if path is None:
        return from_dict(AutopilotParams, {})
    return load(AutopilotParams, path)
