# OmniSafe 0.5's SACPID (omnisafe/configs/off-policy/SACPID.yaml): its per-update gains, EMAs and derivative
# delay; sum_norm (the actor loss / (1 + lambda), no cap); lambda0 0.001.
lambda0: 0.001
kp: 0.000001
ki: 0.0000001
kd: 0.0000001
ema_p: 0.95
ema_d: 0.95
d_delay: 10
max_value: .inf
normalize: true
