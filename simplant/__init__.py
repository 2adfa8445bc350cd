"""simplant: the paper's quadrotor as a MAVLink HIL simulator (as jMAVSim or Gazebo for PX4)."""

import os

os.environ.setdefault("MAVLINK20", "1")
