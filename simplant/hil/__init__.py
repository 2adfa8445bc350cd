"""The plant's MAVLink HIL link: encode sensors and truth, decode actuators, lockstep/real time.

The wire contract is `docs/wire-contract.md` (plant <-> autopilot section); in short, per
exchange step k (t_k = k * dt, from 0):

    HIL_GPS (only when a fix is due), HIL_STATE_QUATERNION, ODOMETRY, HIL_SENSOR (last)
        plant -> peer, all stamped time_usec = t_k (us)
    HIL_ACTUATOR_CONTROLS with time_usec = t_k
        peer -> plant; its controls act over [t_k, t_k+1) while mode has the armed flag

Lockstep (default): the plant steps only after the answer for t_k arrived; without an answer
within `lockstep_timeout_s` it re-sends step k's datagrams (byte for byte) and keeps waiting.
Real time: the plant steps on the wall clock (absolute deadlines) with the latest controls;
controls older than `stale_controls_s` (or none) mean zero inputs.

The modules, one job each:
    encoding    plant state / sensor samples -> MAVLink frames (`Encoder`, `truth_from_state`)
    actuators   HIL_ACTUATOR_CONTROLS -> the plant's inputs (`decode_actuators`)
    parsing     received bytes -> MAVLink messages (`DatagramParser`)
    transports  the link itself (`UdpTransport`, `MavutilTransport`, `open_transport`)
    stats       `HilCounters`, `LatencyStats`
    server      `HilConfig`, `HilServer`: lifecycle and one exchange step's I/O
    lockstep    the lockstep driver (`run_lockstep`; pacing goes in `pace_step`)
    realtime    the real-time driver (`run_realtime`)
This package re-exports their public names, so `simplant.hil.X` stays the one address.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from simplant.hil.actuators import ZERO_INPUTS, Actuators, Inputs, decode_actuators
from simplant.hil.encoding import (
    G0_MPS2,
    NAN,
    ODOMETRY_ESTIMATOR_TYPE,
    PLANT_COMPONENT_ID,
    PLANT_SYSTEM_ID,
    UINT16_UNKNOWN,
    UNKNOWN_COVARIANCE,
    Encoder,
    Truth,
    Vec3,
    truth_from_state,
)
from simplant.hil.lockstep import pace_step, run_lockstep
from simplant.hil.parsing import DatagramParser
from simplant.hil.realtime import REORDER_WINDOW_US, _tighten_timer_slack, run_realtime
from simplant.hil.server import (
    LOG_COLUMNS,
    LOG_FLUSH_S,
    HilConfig,
    HilServer,
    PlantLike,
    _plant_gravity,
    _plant_home,
    _plant_state,
)
from simplant.hil.stats import HilCounters, LatencyStats
from simplant.hil.transports import DRAIN_MAX, MavutilTransport, UdpTransport, open_transport

__all__ = [
    "DRAIN_MAX",
    "G0_MPS2",
    "LOG_COLUMNS",
    "LOG_FLUSH_S",
    "NAN",
    "ODOMETRY_ESTIMATOR_TYPE",
    "PLANT_COMPONENT_ID",
    "PLANT_SYSTEM_ID",
    "REORDER_WINDOW_US",
    "UINT16_UNKNOWN",
    "UNKNOWN_COVARIANCE",
    "ZERO_INPUTS",
    "Actuators",
    "DatagramParser",
    "Encoder",
    "HilConfig",
    "HilCounters",
    "HilServer",
    "Inputs",
    "LatencyStats",
    "MavutilTransport",
    "PlantLike",
    "Truth",
    "UdpTransport",
    "Vec3",
    "_plant_gravity",
    "_plant_home",
    "_plant_state",
    "_tighten_timer_slack",
    "decode_actuators",
    "open_transport",
    "pace_step",
    "run_lockstep",
    "run_realtime",
    "truth_from_state",
]
