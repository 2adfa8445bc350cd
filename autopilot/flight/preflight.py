"""Pre-arm checks: why arming is refused, in PX4's words.

PX4's commander answers a refused arm with a COMMAND_ACK (DENIED) and a STATUSTEXT such as
"Preflight Fail: ekf2 missing data", printed on its console too; this module gives the same
sentence for ours. Pure: the flight logic calls `arming_refusal()` with what it knows and
sends the text it returns (None: arming may go ahead).
"""

from __future__ import annotations

from collections import deque

PREFLIGHT_FAIL = "Preflight Fail: "
ARMING_DENIED = "Arming denied: "


# "Height estimate not stable": the estimate's height spans more than this over the last
# HEIGHT_WINDOW_S while the vehicle sits disarmed. Home is the estimate at arming, so an
# estimate still settling (the first GPS fix resets it to the fix's altitude; baro and the
# later fixes pull it back over ~2.5 s: 0.23 m in the paper-ground demo) put home that far
# above the ground and the landed vehicle read -0.2 m. At rest, settled, the ekf's 1 s span
# is <= 1.8 cm (hover and paper-ground scenarios, 20 s).
HEIGHT_WINDOW_S = 1.0
HEIGHT_UNSTABLE_M = 0.03


def arming_refusal(
    estimate_ok: bool,
    estimate_reason: str,
    on_ground: bool,
    force: bool,
    height_span_m: float = 0.0,
) -> str | None:
    """The refusal text, or None to arm. `estimate_reason`: the estimator's own words for
    why it is not healthy ("waiting for a GPS 3D fix"); `force`: PX4's 21196 magic (skips
    every check, as PX4's force-arm does); `height_span_m`: the estimate's height span over
    the last second (HeightSettle), PX4's "height estimate not stable" check."""
    if force:
        return None
    if not estimate_ok:
        why = estimate_reason.strip() or "not ready"
        return f"{PREFLIGHT_FAIL}estimator: {why}"
    if not on_ground:
        return f"{ARMING_DENIED}not landed"
    if height_span_m > HEIGHT_UNSTABLE_M:
        return f"{PREFLIGHT_FAIL}height estimate not stable"
    return None


class HeightSettle:
    """The span (max - min, m) of the estimate's height over the last HEIGHT_WINDOW_S, fed on
    the control ticks while disarmed (kept at 20 Hz: a crossing of a low-pass cannot fool
    it, and 20 samples cost nothing); a pause in the ticks (> 0.1 s) restarts it."""

    SAMPLE_S = 0.05

    def __init__(self) -> None:
        self._t: float | None = None
        self._samples: deque[tuple[float, float]] = deque()

    def update(self, t_s: float, z_m: float) -> None:
        if self._t is None or not 0.0 <= t_s - self._t < 0.1:
            self._samples.clear()  # a restart must not read as a jump
        self._t = t_s
        q = self._samples
        if q and t_s - q[-1][0] < self.SAMPLE_S:
            return
        q.append((t_s, z_m))
        while q and t_s - q[0][0] > HEIGHT_WINDOW_S:
            q.popleft()

    @property
    def span_m(self) -> float:
        zs = [z for _, z in self._samples]
        return max(zs) - min(zs) if zs else 0.0
