backend: none
project: hcrl_torchrl
mode: offline
