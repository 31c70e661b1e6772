# OmniSafe 0.5's CPPOPID (omnisafe/configs/on-policy/CPPOPID.yaml, omnisafe/common/pid_lagrange.py): its gains,
# EMAs and derivative delay; sum_norm (the surrogate / (1 + lambda), no cap at penalty_max); lambda0 0.001.
lambda0: 0.001
kp: 0.1
ki: 0.01
kd: 0.01
ema_p: 0.95
ema_d: 0.95
d_delay: 10
max_value: .inf
normalize: true
