# TorchRL's MultiAsyncCollector: num_workers processes, each batch from whichever worker is ready (its policy may
# lag by a batch). Worker seeds and resume as with multi_sync.
_target_: torchrl.collectors.MultiAsyncCollector
num_workers: 2
