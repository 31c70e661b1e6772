# RCPO (Tessler, Mankowitz and Mannor, ICLR 2019): PPO on the penalised reward r - lambda c, whose critic
# learns the penalised return; lambda by projected dual ascent on a slower timescale than the policy
# (OmniSafe's RCPO config: lambda0 0.001).
name: rcpo
lambda0: 0.001
lr: 1e-3
lr_end: 1e-3
activation: projection
optimizer: sgd          # sgd: raw += lr (J_c - d) (the paper); adam: Adam on -lambda (J_c - d) (OmniSafe)
max_value: 100.0
normalize: false        # true: the actor's objective / (1 + lambda) (OmniSafe's Lagrangian surrogate)
