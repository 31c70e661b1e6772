"""Micro benchmarks: one component's speed (the harmonic solve and step, envs, collector, update steps, the SAC
loss's paths), its variants side by side in one process."""
