# HarmonicGradientOptimizerWrapper (hcrl_torchrl) around a nested inner optimizer (any optimizer entry, default
# TorchRL's adam). The trainer calls it with the loss's parameters; the harmonic step acts on the actor's
# (trainer lagrangian_sac / lagrangian_ppo with the AgentOptimizationStepper), one inner step moves all.
defaults:
  - /optimizer@optimizer: adam
  - _self_

_target_: hcrl_torchrl.trainers.make_harmonic_optimizer
_partial_: true
optimizer:
  lr: 3.0e-4
  eps: 1.0e-8            # torch's default (TorchRL's adam entry defaults to 1e-4)
rho0: 0.9                # trust region (paper default)
adaptive_rho: true       # rho = rho0 sin(phi/2) (paper App. B.4)
nonfinite: raise
backward: auto
