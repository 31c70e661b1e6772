# TorchRL's LazyTensorStorage: the transitions in memory, on the run's device (device: null)
_target_: torchrl.data.LazyTensorStorage
max_size: 1000000
device: null
