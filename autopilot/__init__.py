"""autopilot: estimation, the paper's finite-time controller, PX4-like MAVLink behaviour."""

import os

os.environ.setdefault("MAVLINK20", "1")
