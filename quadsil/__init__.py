"""Conventions shared by the three programs: frames, the wire contract, config loading.

Nothing here knows about a plant, a controller or a ground station; `simplant`,
`autopilot` and `groundstation` may each import `quadsil`, never one another.
"""

import os

# pymavlink speaks MAVLink 1 unless this is set before its first import.
os.environ.setdefault("MAVLINK20", "1")
# Every link here opens with dialect="common"; without this, importing mavutil first loads
# its default "all" dialect too (~0.25 s of CPU per process start, for nothing).
os.environ.setdefault("MAVLINK_DIALECT", "common")
