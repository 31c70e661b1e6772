# @package transform.vec_norm_v2
# TorchRL's VecNormV2: observations normalised by running statistics, updated by the training env; the
# evaluation env normalises with the training env's statistics, frozen (copied at each evaluation)
_target_: torchrl.envs.VecNormV2
in_keys: [observation]
decay: 0.9999
