# Harmonic Lagrangian (DSAC-HLag / PPO-HLag): the naive multiplier and the harmonic actor step with
# trust region rho0 (top-level key) and the adaptive rho of App. B.4.
name: hlag
lambda0: 0.1
lr: 1e-5
lr_end: 1e-6
activation: softplus
optimizer: sgd          # sgd: raw += lr (J_c - d) (the paper); adam: Adam on -lambda (J_c - d) (OmniSafe)
max_value: 20.0
adaptive_rho: true
normalize: false        # true: the actor's objective / (1 + lambda) (OmniSafe's Lagrangian surrogate)
inactive_step: harmonic  # harmonic (the paper's rule) or lagrangian: the Lagrangian direction while J_c <= d
                         # (not shown to help: docs/objectives.md)
