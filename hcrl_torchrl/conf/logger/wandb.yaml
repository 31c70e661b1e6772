# TorchRL WandbLogger; mode=offline writes <run dir>/wandb/offline-run-*, upload later with `wandb sync`
backend: wandb
project: hcrl_torchrl
mode: offline
