# Harmonic Lagrangian (DSAC-HLag / PPO-HLag): the naive multiplier and the harmonic actor step with
# trust region rho0 (top-level key) and the adaptive rho of App. B.4.
name: hlag
lambda0: 0.1
lr: 1e-5
lr_end: 1e-6
activation: softplus
max_value: 20.0
adaptive_rho: true
