"""groundstation (`gs`): the operator's CLI; talks to any vehicle over MAVLink and zenoh only."""

import os

os.environ.setdefault("MAVLINK20", "1")
