# TorchRL's LazyMemmapStorage: the transitions in memory-mapped files (scratch_dir: null -> a temporary
# directory), for buffers larger than memory; batches are moved to the run's device when sampled
_target_: torchrl.data.LazyMemmapStorage
max_size: 1000000
scratch_dir: null
