# Unconstrained (DSAC / PPO): the actor follows the reward objective only; lambda stays 0.
name: none
lambda0: 0.0
lr: 1.0
lr_end: 1.0
activation: projection
max_value: 20.0
adaptive_rho: true
