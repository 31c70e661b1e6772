# DSAC-HLag with TorchRL's own config-driven trainer; TorchRL's unmodified sota-implementations/sac_trainer/train.py runs it:
#   python <rl>/sota-implementations/sac_trainer/train.py --config-dir conf/torchrl_trainer --config-name dsac_hlag
# The config is hcrl_torchrl/trainers/conf/example/dsac_hlag.yaml (its header lists the overrides); to build on it, use
# `defaults: [example/dsac_hlag, _self_]` in a config of your own. This file only adds the package's entries to Hydra's
# search path, for a source tree where hcrl_torchrl is not installed (installed: its search-path plugin does it).
defaults:
  - example/dsac_hlag
  - _self_

hydra:
  searchpath:
    - pkg://hcrl_torchrl.trainers.conf
