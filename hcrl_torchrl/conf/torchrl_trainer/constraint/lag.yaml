# Lag: the plain Lagrangian step, the sum of every loss_* entry (TorchRL's DefaultOptimizationStepper's)
name: lag
harmonic: false
