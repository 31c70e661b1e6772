"""hcrl_torchrl: Harmonic Constrained RL (HCRL) for TorchRL.

Top level: the harmonic solve (:mod:`.harmonic`), the harmonic step as a function (:mod:`.backward`) and its
optimizer facade (:mod:`.optim`), the multipliers (:mod:`.multipliers`), the constraint methods as strategy
objects (:mod:`.constraints`), CPO's trust-region step (:mod:`.cpo`), argument checks (:mod:`.validation`) and state snapshots (:mod:`.state`). Subpackages:
:mod:`.objectives` (TensorDict losses), :mod:`.envs` (the tasks), :mod:`.planar` (the planar benchmark),
:mod:`.training` (agents, loop, runs, campaigns, reports).
"""

from .harmonic import HarmonicStats, adaptive_rho, harmonic_gradient, harmonic_weights
from .constraints import (CONSTRAINTS, ConstraintMethod, ConstraintSpec, HarmonicLagrangian, PenalizedReward,
                          TrustRegion, WeightedSum, constraint_method, constraint_spec, register_constraint)
from .backward import harmonic_backward
from .multipliers import ConstantMultiplier, IPOBarrier, LagrangeMultiplier, Multiplier, PIDLagrangeMultiplier
from .optim import HarmonicGradientOptimizerWrapper

__version__ = "0.1.0"

# the losses import torchrl and tensordict: loaded on first use, so that the maths core (harmonic, optim,
# multipliers, constraints: torch only) can be imported without them (tests/test_harmonic.py checks)
_LAZY = {"LagrangianPPOLoss": ".objectives", "LagrangianSACLoss": ".objectives",
         "finished_episode_cost": ".objectives"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted({*globals(), *_LAZY})

__all__ = [
    "CONSTRAINTS",
    "ConstantMultiplier",
    "ConstraintMethod",
    "ConstraintSpec",
    "HarmonicLagrangian",
    "PenalizedReward",
    "TrustRegion",
    "WeightedSum",
    "constraint_method",
    "harmonic_backward",
    "IPOBarrier",
    "Multiplier",
    "constraint_spec",
    "register_constraint",
    "HarmonicGradientOptimizerWrapper",
    "HarmonicStats",
    "LagrangeMultiplier",
    "LagrangianPPOLoss",
    "LagrangianSACLoss",
    "PIDLagrangeMultiplier",
    "adaptive_rho",
    "finished_episode_cost",
    "harmonic_gradient",
    "harmonic_weights",
]
