# VelocityCost (hcrl_torchrl): cost = 1 when x_velocity (planar: the speed) exceeds threshold, Safety-Gymnasium's
# velocity rule, for a Gymnasium MuJoCo env whose info reader writes x_velocity (see docs/envs.md).
_target_: hcrl_torchrl.envs.VelocityCost
threshold: ???
planar: false
