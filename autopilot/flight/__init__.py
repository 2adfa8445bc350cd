"""Flight logic: arming, modes, takeoff/land, hold, reference smoothing."""
