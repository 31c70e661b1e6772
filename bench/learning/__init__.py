"""Learning checks: short training runs and the planar ablation; their figures are returns and costs, not
times."""
