# OmniSafe 0.5's Lagrange multiplier (omnisafe/common/lagrange.py; SACLag.yaml: Adam at lambda_lr 1e-5, lambda0 0.001,
# clipped at 0 with no upper bound) and its normalised surrogate, the actor's objective / (1 + lambda).
lambda0: 0.001
lr: 1e-5
lr_end: 1e-5
activation: projection
optimizer: adam
max_value: .inf
normalize: true
