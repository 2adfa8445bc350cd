"""Pre-arm checks: why arming is refused, in PX4's words.

PX4's commander answers a refused arm with a COMMAND_ACK (DENIED) and a STATUSTEXT such as
"Preflight Fail: ekf2 missing data", printed on its console too; this module gives the same
sentence for ours. Pure: the flight logic calls `arming_refusal()` with what it knows and
sends the text it returns (None: arming may go ahead).
"""

from __future__ import annotations

PREFLIGHT_FAIL = "Preflight Fail: "
ARMING_DENIED = "Arming denied: "


def arming_refusal(
    estimate_ok: bool, estimate_reason: str, on_ground: bool, force: bool
) -> str | None:
    """The refusal text, or None to arm. `estimate_reason`: the estimator's own words for
    why it is not healthy ("waiting for a GPS 3D fix"); `force`: PX4's 21196 magic (skips
    every check, as PX4's force-arm does)."""
    if force:
        return None
    if not estimate_ok:
        why = estimate_reason.strip() or "not ready"
        return f"{PREFLIGHT_FAIL}estimator: {why}"
    if not on_ground:
        return f"{ARMING_DENIED}not landed"
    return None
