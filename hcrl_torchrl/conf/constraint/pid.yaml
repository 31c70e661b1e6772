# PID Lagrangian (Stooke et al. 2020; DSAC-PIDLag / PPO-PIDLag); paper Table 8 gains.
name: pid
lambda0: 0.1
max_value: 20.0
kp: 0.1
ki: 0.005
kd: 0.001
ema_p: 0.0               # EMA of the proportional term (OmniSafe's CPPOPID: 0.95)
ema_d: 0.0               # EMA of the cost the derivative term differences (CPPOPID: 0.95)
d_delay: 1               # the derivative compares with the smoothed cost this many updates ago (CPPOPID: 10)
normalize: false         # true: the actor's objective / (1 + lambda) (OmniSafe's sum_norm)
