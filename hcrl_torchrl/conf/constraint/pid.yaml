# PID Lagrangian (Stooke et al. 2020; DSAC-PIDLag / PPO-PIDLag); paper Table 8 gains.
name: pid
lambda0: 0.1
max_value: 20.0
kp: 0.1
ki: 0.005
kd: 0.001
