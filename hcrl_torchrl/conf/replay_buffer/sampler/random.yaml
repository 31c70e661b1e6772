# TorchRL's RandomSampler: uniform over the stored transitions
_target_: torchrl.data.RandomSampler
