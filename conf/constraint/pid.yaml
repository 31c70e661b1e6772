# PID Lagrangian (Stooke et al. 2020; DSAC-PIDLag / PPO-PIDLag); paper Table 8 gains.
name: pid
lambda0: 0.1
lr: 1e-5
lr_end: 1e-6
activation: softplus
max_value: 20.0
kp: 0.1
ki: 0.005
kd: 0.001
adaptive_rho: true
