# TorchRL CSVLogger: <run dir>/logs/scalars/<metric>.csv (no account needed)
backend: csv
project: hcrl_torchrl
mode: offline
