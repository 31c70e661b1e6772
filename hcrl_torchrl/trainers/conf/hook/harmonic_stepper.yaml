# HarmonicOptimizationStepper (hcrl_torchrl): every loss's backward, the actor's through the harmonic wrapper
# (harmonic: true, HLag) or the sum of every loss_* entry, TorchRL's DefaultOptimizationStepper (false, Lag);
# then one optimizer step.
_target_: hcrl_torchrl.trainers.HarmonicOptimizationStepper
harmonic: true
