"""MAVLink links: the plant (HIL) link and the ground-station/API links."""
