# TorchRL's MultiSyncCollector: num_workers processes, each with its own env (worker i seeded seed + 100000 i),
# one batch gathered from all of them per iteration; policy weights synchronised after every batch. A resumed run
# restarts the workers' episodes from their seeds (their env states are not checkpointed).
_target_: torchrl.collectors.MultiSyncCollector
num_workers: 2
