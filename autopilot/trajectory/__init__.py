"""The onboard reference library: smooth trajectories with analytic derivatives."""
