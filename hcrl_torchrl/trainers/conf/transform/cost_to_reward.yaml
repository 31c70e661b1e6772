# CostToReward (hcrl_torchrl): a cost reported as an observation (TorchRL's SafetyGymnasiumEnv: float64, shape [...])
# moved into the reward spec as float32 [..., 1], where RewardSum, GAE and the Lagrangian losses read it.
_target_: hcrl_torchrl.envs.CostToReward
in_key: cost
out_key: cost
