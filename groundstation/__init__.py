"""groundstation (`gs`): the operator's CLI; talks to any vehicle over MAVLink and zenoh only."""

import os

os.environ.setdefault("MAVLINK20", "1")
# mavutil's default dialect stays "all" here (not "common" as in simplant and the autopilot,
# 0.14 s more per start): with "common" loaded at import, a torn tlog that gs recorded read
# back with a None message for a STATUSTEXT (tests/e2e/test_kill9_recordings.py, session 5).

# pymavlink.mavutil imports mavexpression (log-filter expressions, which gs never evaluates),
# and through it numpy: 0.37 s of CPU of a ~1 s start-up of every gs command. Loaded lazily,
# it costs nothing unless a condition string is evaluated. gs commands that need numpy
# (trajectories, plots) import it themselves.
from quadsil.lazyimport import import_lazily

import_lazily("pymavlink.mavexpression")
# mavutil also imports the MAVLink 1 "all" dialect (for pyinstaller, it says): 0.1 s, unused.
import_lazily("pymavlink.dialects.v10.all")
