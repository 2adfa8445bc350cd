"""Pre-arm checks: why arming is refused, in PX4's words.

PX4's commander answers a refused arm with a COMMAND_ACK (DENIED) and a STATUSTEXT such as
"Preflight Fail: ekf2 missing data", printed on its console too; this module gives the same
sentence for ours. Pure: the flight logic calls `arming_refusal()` with what it knows and
sends the text it returns (None: arming may go ahead).
"""

from __future__ import annotations

PREFLIGHT_FAIL = "Preflight Fail: "
ARMING_DENIED = "Arming denied: "


# "Height estimate not stable": the estimate's height this far from its own 0.5 s low-pass
# while the vehicle sits disarmed. Home is the estimate at arming, so an estimate still
# settling (after the first GPS fix resets it to the fix's altitude, baro and the later fixes
# pull it back over ~1 s: 0.2 m in the demo) put home that far above or below the ground,
# and the landed vehicle read -0.2 m. At rest the estimate's wander is ~1 cm/s (0.5 cm here).
HEIGHT_LP_TAU_S = 0.5
HEIGHT_UNSTABLE_M = 0.03


def arming_refusal(
    estimate_ok: bool,
    estimate_reason: str,
    on_ground: bool,
    force: bool,
    height_unsettled_m: float = 0.0,
) -> str | None:
    """The refusal text, or None to arm. `estimate_reason`: the estimator's own words for
    why it is not healthy ("waiting for a GPS 3D fix"); `force`: PX4's 21196 magic (skips
    every check, as PX4's force-arm does); `height_unsettled_m`: how far the estimate's height
    is from its low-pass (HeightSettle), PX4's "height estimate not stable" check."""
    if force:
        return None
    if not estimate_ok:
        why = estimate_reason.strip() or "not ready"
        return f"{PREFLIGHT_FAIL}estimator: {why}"
    if not on_ground:
        return f"{ARMING_DENIED}not landed"
    if abs(height_unsettled_m) > HEIGHT_UNSTABLE_M:
        return f"{PREFLIGHT_FAIL}height estimate not stable"
    return None


class HeightSettle:
    """The estimate's height minus its HEIGHT_LP_TAU_S low-pass (m), fed on the control ticks
    while disarmed; a pause in the ticks (> 0.1 s) or a first sample restarts it."""

    def __init__(self) -> None:
        self._t: float | None = None
        self._lp = 0.0
        self.deviation_m = 0.0

    def update(self, t_s: float, z_m: float) -> float:
        if self._t is None or not 0.0 <= t_s - self._t < 0.1:
            self._lp = z_m  # a restart must not read as a jump
        else:
            self._lp += min(1.0, (t_s - self._t) / HEIGHT_LP_TAU_S) * (z_m - self._lp)
        self._t = t_s
        self.deviation_m = z_m - self._lp
        return self.deviation_m
