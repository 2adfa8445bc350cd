"""Control laws: the paper finite-time controller, PID and SMC baselines."""
