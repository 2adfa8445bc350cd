"""The PX4 API-link client the e2e tests use: it lives in experiments/px4_client.py (shared
with `make compare`, experiments/px4_offboard.py); this name is kept for the tests."""

from experiments.px4_client import EARTH_RADIUS_M, PX4_MODES, Px4Client, mavlink

__all__ = ["EARTH_RADIUS_M", "PX4_MODES", "Px4Client", "mavlink"]
