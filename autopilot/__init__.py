"""autopilot: estimation, the paper's finite-time controller, PX4-like MAVLink behaviour."""

import os

os.environ.setdefault("MAVLINK20", "1")
# Every link here opens with dialect="common"; without this, importing mavutil first loads
# its default "all" dialect too (~0.25 s of CPU per process start, for nothing).
os.environ.setdefault("MAVLINK_DIALECT", "common")

from quadsil.lazyimport import import_lazily

# mavutil imports the MAVLink 1 "all" dialect at its top (0.1 s of start-up, unused here).
import_lazily("pymavlink.dialects.v10.all")
