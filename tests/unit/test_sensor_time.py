"""How the autopilot takes a HIL_SENSOR's time (autopilot.loop.sensor_time_kind): a late copy
of an earlier step (reordered by the network, or held by a busy machine) must not pass for a
restarted plant, which disarms a flying vehicle."""

from __future__ import annotations

import pytest

from autopilot.loop import DUPLICATE, NEXT, RESTART, STALE, STALE_WINDOW_US, sensor_time_kind
from quadsil import wire

R = wire.HIL_SENSOR_RESET
STEP = 2_000  # 500 Hz


@pytest.mark.parametrize(
    ("usec", "last", "flags", "kind"),
    [
        (0, -1, R, NEXT),  # the first sample, reset bit and all
        (10 * STEP, 9 * STEP, 0, NEXT),
        (9 * STEP, 9 * STEP, 0, DUPLICATE),  # re-sent: answer again
        (9 * STEP, 9 * STEP, R, DUPLICATE),  # a re-sent first sample keeps its bit
        (8 * STEP, 9 * STEP, 0, STALE),  # reordered: one step late (CI saw this under load)
        (9 * STEP - STALE_WINDOW_US, 9 * STEP, 0, STALE),
        (9 * STEP - STALE_WINDOW_US - 1, 9 * STEP, 0, RESTART),  # far back: a new plant run
        (0, 60_000_000, 0, RESTART),  # a foreign simulator restarted without the bit
        (0, 60_000_000, R, RESTART),
        (10 * STEP, 9 * STEP, R, RESTART),  # the bit says so, even forward
    ],
)
def test_sensor_time_kind(usec: int, last: int, flags: int, kind: str) -> None:
    assert sensor_time_kind(usec, last, flags) == kind
