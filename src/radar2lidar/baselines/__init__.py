"""Non-learned and single-sensor baselines."""
