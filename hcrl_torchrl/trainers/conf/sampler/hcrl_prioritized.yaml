# Prioritized replay (Schaul et al. 2016) for trainer lagrangian_sac: TorchRL's PrioritizedSampler where its C++
# segment trees load, else hcrl_torchrl.replay.TensorPrioritizedSampler (the same rule in plain torch; the fallback
# is logged). The agent sets priorities from the reward critics' TD error after each update. TorchRL's own
# `sampler: prioritized` entry reaches the same factory with replay_buffer.sampler._target_=hcrl_torchrl.trainers.prioritized_sampler
_target_: hcrl_torchrl.trainers.prioritized_sampler
max_capacity: ???        # the storage's max_size
alpha: 0.7
beta: 0.5
eps: 1.0e-8
reduction: null          # TorchRL's (max); the fallback supports max only
