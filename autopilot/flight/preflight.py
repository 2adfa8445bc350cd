"""Pre-arm checks: why arming is refused, in PX4's words.

PX4's commander answers a refused arm with a COMMAND_ACK (DENIED) and a STATUSTEXT such as
"Preflight Fail: ekf2 missing data", printed on its console too; this module gives the same
sentence for ours. Pure: the flight logic calls `arming_refusal()` with what it knows and
sends the text it returns (None: arming may go ahead).
"""

from __future__ import annotations

import math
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
HEIGHT_NOT_STABLE = "height estimate not stable"  # the autopilot's estimate reason then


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


class HeightSettle:
    """The span (max - min, m) of the estimate's height over the last HEIGHT_WINDOW_S, fed on
    the control ticks while disarmed, so arming waits for a full second of settled height.
    Kept at 20 Hz: a crossing of a low-pass cannot fool a span, and 20 samples cost nothing.
    A pause in the ticks (> 0.1 s) restarts it."""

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
    def settled(self) -> bool:
        return self.span_m <= HEIGHT_UNSTABLE_M

    @property
    def span_m(self) -> float:
        """inf until the samples cover the whole window: just after boot the estimate sits
        at its first fix for a moment before it starts to settle (the demo armed at 0.18 s)."""
        q = self._samples
        if not q or q[-1][0] - q[0][0] < HEIGHT_WINDOW_S - 1.5 * self.SAMPLE_S:
            return math.inf
        zs = [z for _, z in q]
        return max(zs) - min(zs)
