# TorchRL's Collector: the env(s) and the policy stepped in this process. The only collector whose env state is
# part of the checkpoint (exact resume); env.num_envs > 1 batches worlds inside the one env.
# Any other Collector argument: +collector.<name>=<value>
_target_: torchrl.collectors.Collector
