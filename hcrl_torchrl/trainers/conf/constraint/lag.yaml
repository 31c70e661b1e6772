# Lag: the plain Lagrangian actor step (the reward objective plus lambda times the cost objective)
name: lag
adaptive_rho: false
