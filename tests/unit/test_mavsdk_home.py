"""The MAVSDK tests plan missions around a known home, never a NaN one (tests/support)."""

from __future__ import annotations

import math
from types import SimpleNamespace as NS

import pytest

from tests.support.mavsdk_home import known_home


class FakeTelemetry:
    """MAVSDK's Telemetry before and after HOME_POSITION: home() NaN for the first calls."""

    def __init__(self, unknown_calls: int) -> None:
        self.calls = 0
        self.unknown_calls = unknown_calls

    def _known(self) -> bool:
        return self.calls > self.unknown_calls

    def health(self):
        self.calls += 1
        return NS(is_home_position_ok=self._known())

    def home(self):
        if not self._known():
            return NS(latitude_deg=math.nan, longitude_deg=math.nan, absolute_altitude_m=math.nan)
        return NS(latitude_deg=47.397742, longitude_deg=8.545594, absolute_altitude_m=488.0)


def test_known_home_waits_for_home_position() -> None:
    h = known_home(FakeTelemetry(unknown_calls=3), timeout_s=5.0)
    assert h.latitude_deg == pytest.approx(47.397742)
    assert h.longitude_deg == pytest.approx(8.545594)


def test_known_home_never_returns_nan() -> None:
    with pytest.raises(TimeoutError, match="HOME_POSITION"):
        known_home(FakeTelemetry(unknown_calls=10**9), timeout_s=0.3)


def test_the_mavsdk_mission_test_plans_around_a_known_home() -> None:
    """The e2e read tel.home() right after the subscriptions delivered: a race with the first
    HOME_POSITION (NaN home -> waypoints left out of the upload -> only the DO_CHANGE_SPEED
    items flown: no takeoff, progress 0/2)."""
    from pathlib import Path

    src = (Path(__file__).parents[1] / "e2e" / "test_mavsdk_streams.py").read_text()
    assert "tel.home()" not in src
    assert "known_home(tel" in src
