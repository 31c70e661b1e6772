# @package transform.reward_clipping
# TorchRL's RewardClipping on the training env (TAR and the evaluation env unaffected)
_target_: torchrl.envs.RewardClipping
clamp_min: -10.0
clamp_max: 10.0
in_keys: [reward]
