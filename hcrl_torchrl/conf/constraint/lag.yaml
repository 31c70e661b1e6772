# Naive Lagrangian (DSAC-Lag / PPO-Lag): lambda <- lambda + beta1 (J_c - d); paper Table 8:
# lambda0 0.1, SoftPlus, beta1 1e-5 -> 1e-6, max 20.
name: lag
lambda0: 0.1
lr: 1e-5
lr_end: 1e-6
activation: softplus
optimizer: sgd          # sgd: raw += lr (J_c - d) (the paper); adam: Adam on -lambda (J_c - d) (OmniSafe)
max_value: 20.0
normalize: false        # true: the actor's objective / (1 + lambda) (OmniSafe's Lagrangian surrogate)
