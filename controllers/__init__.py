"""Controllers of finsim: PID position control, state estimation, inverse gait search."""
