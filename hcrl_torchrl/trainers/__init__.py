"""HCRL in TorchRL's config-driven Trainers (``torchrl.trainers``, ``torchrl.trainers.algorithms.configs``).

Config entries (package data under ``hcrl_torchrl/trainers/conf``, on Hydra's search path once the package is
installed, through the ``hydra_plugins.hcrl_torchrl_searchpath`` plugin) name these classes and factories as
their ``_target_``; ``docs/torchrl_trainer.md`` lists them.
"""

from .components import (env_dims, make_harmonic_optimizer, prioritized_sampler, qvalue_model, seed_everything,
                         tanh_normal_actor, value_model)
from .hooks import MultiplierUpdateHook
from .stepper import AgentOptimizationStepper
from .trainers import (LagrangianPPOTrainer, LagrangianSACTrainer, make_lagrangian_ppo_trainer,
                       make_lagrangian_sac_trainer)

__all__ = [
    "AgentOptimizationStepper",
    "LagrangianPPOTrainer",
    "LagrangianSACTrainer",
    "MultiplierUpdateHook",
    "env_dims",
    "make_harmonic_optimizer",
    "make_lagrangian_ppo_trainer",
    "make_lagrangian_sac_trainer",
    "prioritized_sampler",
    "qvalue_model",
    "seed_everything",
    "tanh_normal_actor",
    "value_model",
]
