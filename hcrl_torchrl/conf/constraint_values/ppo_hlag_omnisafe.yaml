# OmniSafe 0.5's Lagrange multiplier (omnisafe/common/lagrange.py; PPOLag.yaml: Adam at lambda_lr 0.035, lambda0 0.001,
# clipped at 0 with no upper bound) and its normalised surrogate, the actor's objective / (1 + lambda).
lambda0: 0.001
lr: 0.035
lr_end: 0.035
activation: projection
optimizer: adam
max_value: .inf
normalize: true
