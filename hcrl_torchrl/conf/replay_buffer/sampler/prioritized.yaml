# Prioritized replay (Schaul et al. 2016): priorities from the reward critics' TD error (the loss's "td_error"
# key) after each update; the importance weights (priority_weight) scale the critics' losses. TorchRL's
# PrioritizedSampler where its C++ segment trees load, else hcrl_torchrl.replay.TensorPrioritizedSampler, the
# same rule in plain torch (hcrl_torchrl/replay.py says why)
_target_: hcrl_torchrl.replay.prioritized_sampler
max_capacity: ${replay_buffer.storage.max_size}
alpha: 0.7
beta: 0.5
