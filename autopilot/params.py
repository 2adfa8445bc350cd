"""The autopilot process's own parameters (loop, flight logic, estimator choice, links).

Controller gains live in the controller's own file (autopilot/control/gains.toml); this file
says which controller and which gains file to use. Defaults are sane for the paper's vehicle;
`autopilot --params FILE` overrides any subset, validated with file/key/problem errors.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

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
    # PX4's RTL_RETURN_ALT (range 0..150 m); PX4's default 60 m would cross this SIL's 50 m
    # geofence (GF_MAX_VER_DIST) and take a minute at its 1 m/s climb.
    rtl_return_alt_m: float = field(
        default=10.0,
        metadata=spec(
            min=0.0, max=150.0, unit="m", doc="RTL: climb to this above home before returning"
        ),
    )
    autostart_trajectory: str = field(
        default="",
        metadata=spec(doc="experiments: arm at boot and fly this trajectory in absolute frame"),
    )
    # its keyword parameters (a scenario's [reference] params), e.g. { end_m = [1, 0, 2] };
    # checked by the trajectory library when the autostart builds it
    autostart_params: dict[str, Any] = field(
        default_factory=dict, metadata=spec(doc="experiments: the autostart trajectory's params")
    )


@dataclass(frozen=True)
class EstimatorChoice:
    name: str = field(default="ekf", metadata=spec(choices=("ekf", "mocap", "truth")))
    params: str = field(
        default="", metadata=spec(doc="estimator TOML file (noise, origin...); empty = defaults")
    )


@dataclass(frozen=True)
class ControllerChoice:
    name: str = field(default="ft", metadata=spec(choices=("ft", "pid", "smc", "ft_tuned")))
    params: str = field(default="", metadata=spec(doc="gains TOML file; empty = defaults"))


@dataclass(frozen=True)
class StreamParams:
    heartbeat_hz: float = field(default=1.0, metadata=spec(min=0.1, max=50.0, unit="Hz"))
    local_position_hz: float = field(default=30.0, metadata=spec(min=0.0, max=500.0, unit="Hz"))
    attitude_hz: float = field(default=50.0, metadata=spec(min=0.0, max=500.0, unit="Hz"))


@dataclass(frozen=True)
class FailsafeParams:
    """Failsafe triggers and actions (PX4's parameters and enum values, see docs/parameters.md)."""

    gcs_loss_timeout_s: int = field(
        default=10,
        metadata=spec(min=1, max=300, unit="s", doc="COM_DL_LOSS_T: no GCS heartbeat this long"),
    )
    gcs_loss_action: int = field(
        default=0,  # PX4's default too: a SIL driven by short-lived CLI commands has no GCS
        metadata=spec(
            choices=(0, 1, 2, 3), doc="NAV_DLL_ACT: 0 disabled, 1 hold, 2 return, 3 land"
        ),
    )
    action_delay_s: float = field(
        default=5.0,
        metadata=spec(
            min=0.0, max=25.0, unit="s", doc="COM_FAIL_ACT_T: hold this long before the action"
        ),
    )
    offboard_loss_timeout_s: float = field(
        default=1.0,
        metadata=spec(min=0.1, max=60.0, unit="s", doc="COM_OF_LOSS_T: offboard stream lost"),
    )
    offboard_loss_action: int = field(
        default=0,
        metadata=spec(
            choices=(0, 3, 4, 5),
            doc="COM_OBL_RC_ACT: 0 position hold, 3 return, 4 land, 5 hold (loiter)",
        ),
    )
    offboard_loss_land_s: float = field(
        default=10.0,
        metadata=spec(
            min=0.0, max=600.0, unit="s", doc="offboard lost: land after holding this long; 0 never"
        ),
    )


@dataclass(frozen=True)
class GeofenceParams:
    action: int = field(
        default=2,
        metadata=spec(
            choices=(0, 1, 2, 3, 5), doc="GF_ACTION: 0 none, 1 warn, 2 hold, 3 return, 5 land"
        ),
    )
    max_hor_dist_m: float = field(
        default=100.0,
        metadata=spec(min=0.0, max=10000.0, unit="m", doc="GF_MAX_HOR_DIST from home; 0 = off"),
    )
    max_ver_dist_m: float = field(
        default=50.0,
        metadata=spec(min=0.0, max=10000.0, unit="m", doc="GF_MAX_VER_DIST above home; 0 = off"),
    )


@dataclass(frozen=True)
class MissionParams:
    cruise_speed_mps: float = field(
        default=1.0,
        metadata=spec(min=0.1, max=20.0, unit="m/s", doc="MPC_XY_CRUISE: mission speed"),
    )
    acceptance_radius_m: float = field(
        default=0.3,
        metadata=spec(min=0.05, max=200.0, unit="m", doc="NAV_ACC_RAD: waypoint reached"),
    )
    min_alt_m: float = field(
        default=0.5,
        metadata=spec(min=0.0, max=100.0, unit="m", doc="lowest waypoint altitude above home"),
    )
    max_items: int = field(
        default=256, metadata=spec(min=1, max=10000, doc="largest mission accepted")
    )


@dataclass(frozen=True)
class AutopilotParams:
    loop: LoopParams = field(default_factory=LoopParams)
    flight: FlightParams = field(default_factory=FlightParams)
    estimator: EstimatorChoice = field(default_factory=EstimatorChoice)
    controller: ControllerChoice = field(default_factory=ControllerChoice)
    streams: StreamParams = field(default_factory=StreamParams)
    telemetry: TelemetryConfig = field(default_factory=TelemetryConfig)
    failsafe: FailsafeParams = field(default_factory=FailsafeParams)
    geofence: GeofenceParams = field(default_factory=GeofenceParams)
    mission: MissionParams = field(default_factory=MissionParams)


def load_params(path: str | Path | None) -> AutopilotParams:
    """The packaged defaults, overridden by `path` if given."""
    if path is None:
        return from_dict(AutopilotParams, {})
    return load(AutopilotParams, path)
