"""The wire contract in code: ports, actuator mapping, flags, zenoh keys.

`docs/wire-contract.md` describes the same things for people and foreign programs; a test
checks that the two agree. Change one, change both.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from quadsil.frames import flu_to_frd

# --- ports (PX4 SITL's, all on loopback by default) ---------------------------------
PLANT_PORT = 4560  # simplant listens (udpin); autopilot sends first (udpout)
GCS_PORT = 14550  # ground stations listen; autopilot sends to it (udpout)
API_PORT = 14540  # MAVSDK-style API clients listen; autopilot sends to it (udpout)
GCS_BIND_PORT = 18570  # the autopilot's own GCS port, answering any client (+ instance)
API_BIND_PORT = 14580  # the autopilot's own API port (+ instance)
ZENOH_PORT = 7447  # the autopilot's zenoh peer listens on this TCP port (+ instance)
ZENOH_ENDPOINT = f"tcp/127.0.0.1:{ZENOH_PORT}"  # autopilot's zenoh peer listens here
# Lockstep polling window (`simplant/autopilot --spin-us`): [0, SPIN_MAX_US] microseconds.
SPIN_MAX_US = 100_000.0

DEFAULT_PLANT_LISTEN = f"udpin:127.0.0.1:{PLANT_PORT}"
DEFAULT_PLANT_CONNECT = f"udpout:127.0.0.1:{PLANT_PORT}"
DEFAULT_GCS = f"udpout:127.0.0.1:{GCS_PORT}"
DEFAULT_API = f"udpout:127.0.0.1:{API_PORT}"

# --- actuator mapping (HIL_ACTUATOR_CONTROLS.controls) ------------------------------
# controls[0] = u1 / full thrust in [0, 1]; controls[1..3] = body-FRD moments / full moment in
# [-1, 1]. The full scale is the VEHICLE's: the plant's vehicle file (thrust_max_n,
# moment_max) and the autopilot's limits (QS_U1_MAX, QS_MOM_MAX) must say the same, which the
# full-scale announcement below lets the plant check. These are the paper vehicle's values,
# the default of both sides.
THRUST_MAX_N = 9.0
MOMENT_MAX = 8.0

MAV_MODE_FLAG_SAFETY_ARMED = 128  # HIL_ACTUATOR_CONTROLS.mode bit: controls apply
HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP = 1  # HIL_ACTUATOR_CONTROLS.flags bit

# Full-scale announcement: the autopilot sends these NAMED_VALUE_FLOATs on the plant link with
# its first heartbeats (and when the values change); a plant whose vehicle says otherwise
# refuses the pair (`full_scale_mismatch`). A peer that sends none is not checked.
FULL_THRUST_NAME = "THR_FULL_N"  # value: N that controls[0] = 1 means
FULL_MOMENT_NAME = "MOM_FULL"  # value: moment that |controls[1..3]| = 1 means
FULL_SCALE_RTOL = 1e-4  # float32 on the wire; a real mismatch is percent, not ppm

# HIL_SENSOR.fields_updated bits (MAVLink common HIL_SENSOR_UPDATED_FLAGS)
HIL_SENSOR_ACCEL = 0b111
HIL_SENSOR_GYRO = 0b111 << 3
HIL_SENSOR_MAG = 0b111 << 6
HIL_SENSOR_BARO = (1 << 9) | (1 << 11) | (1 << 12)  # abs pressure, pressure alt, temperature
HIL_SENSOR_RESET = 1 << 31  # the sensor stream restarted (plant reset): estimators re-initialise


def controls_from_inputs(
    u: Sequence[float], thrust_full_n: float = THRUST_MAX_N, moment_full: float = MOMENT_MAX
) -> list[float]:
    """Internal inputs (u1 thrust N, u2..u4 body-FLU moments as in the paper) -> the 16
    HIL_ACTUATOR_CONTROLS floats, relative to the full scale (the autopilot's limits).
    Moments go on the wire in body FRD; values are clamped to the ranges above (the plant
    would clamp them anyway). Non-finite values become 0."""
    mx, my, mz = flu_to_frd((u[1], u[2], u[3]))
    return [
        _clamp(u[0] / thrust_full_n, 0.0, 1.0),
        _clamp(mx / moment_full, -1.0, 1.0),
        _clamp(my / moment_full, -1.0, 1.0),
        _clamp(mz / moment_full, -1.0, 1.0),
        *_UNUSED_CONTROLS,
    ]


_UNUSED_CONTROLS = (0.0,) * 12  # controls[4..15]


def inputs_from_controls(
    controls: Sequence[float],
    thrust_full_n: float = THRUST_MAX_N,
    moment_full: float = MOMENT_MAX,
) -> tuple[tuple[float, float, float, float], int]:
    """HIL_ACTUATOR_CONTROLS.controls -> (applied internal inputs (u1 N, u2..u4 FLU), number
    of non-finite entries among controls[0..3], each of which was taken as 0).

    Clamping here *is* the plant's actuator saturation: thrust in [0, thrust_full_n] N,
    moments in [-moment_full, moment_full] (the vehicle file's limits).
    """
    bad = 0
    c = []
    for v in controls[:4]:
        v = float(v)
        if not math.isfinite(v):
            bad += 1
            v = 0.0
        c.append(v)
    thrust = _clamp(c[0], 0.0, 1.0) * thrust_full_n
    m_frd = [_clamp(c[i], -1.0, 1.0) * moment_full for i in (1, 2, 3)]
    mx, my, mz = flu_to_frd(m_frd)
    return (thrust, mx, my, mz), bad


def full_scale_mismatch(name: str, announced: float, configured: float) -> str | None:
    """Why an announced full scale (NAMED_VALUE_FLOAT `name`) cannot fly with the configured
    one, or None when they agree (within float32 rounding) or `name` is not a full scale."""
    what = {FULL_THRUST_NAME: ("thrust", "N"), FULL_MOMENT_NAME: ("moment", "")}.get(name)
    if what is None:
        return None
    if math.isfinite(announced) and math.isclose(announced, configured, rel_tol=FULL_SCALE_RTOL):
        return None
    kind, unit = what
    return (
        f"full-scale {kind} mismatch: the autopilot sends {name} = {announced:g}{unit and ' '}"
        f"{unit}, this vehicle's limit is {configured:g}{unit and ' '}{unit}; normalised "
        f"{kind} on the wire would mean different values on the two sides. Make the "
        f"autopilot's limit (QS_U1_MAX / QS_MOM_MAX, [limits] in its gains file) equal the "
        f"vehicle file's thrust_max_n / moment_max"
    )


def _clamp(v: float, lo: float, hi: float) -> float:
    if not math.isfinite(v):
        return 0.0 if lo <= 0.0 <= hi else lo
    return lo if v < lo else hi if v > hi else v


# --- zenoh ----------------------------------------------------------------------------
ZENOH_PREFIX = "quadsil"
TELEMETRY_TOPICS = ("state", "reference", "control", "observer", "timing", "status")


def zenoh_key(sysid: int, topic: str) -> str:
    """Key expression of one telemetry topic: quadsil/<sysid>/<topic>."""
    return f"{ZENOH_PREFIX}/{int(sysid)}/{topic}"
