# @package transform.reward_scaling
# TorchRL's RewardScaling on the training env: reward -> loc + scale * reward (the reported TAR, episode_reward,
# stays the unscaled return; the evaluation env is not scaled)
_target_: torchrl.envs.RewardScaling
loc: 0.0
scale: 1.0
in_keys: [reward]
