"""The training scripts' Hydra configs (package data, so that an installed wheel runs the scripts; the repository's
top-level conf/ links here)."""
