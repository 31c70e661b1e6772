"""Hydra search-path plugin: hcrl_torchrl's config entries for TorchRL's config-driven trainers."""
