"""hcrl_torchrl: Harmonic Constrained RL (HCRL) for TorchRL.

Top level: the harmonic solve (:mod:`.harmonic`) and its optimizer wrapper (:mod:`.optim`), the multipliers
(:mod:`.multipliers`), the constraint-method specs (:mod:`.constraints`), CPO's trust-region step
(:mod:`.cpo`), argument checks (:mod:`.validation`) and state snapshots (:mod:`.state`). Subpackages:
:mod:`.objectives` (TensorDict losses), :mod:`.envs` (the tasks), :mod:`.planar` (the planar benchmark),
:mod:`.training` (agents, loop, runs, campaigns, reports).
"""

from .harmonic import HarmonicStats, adaptive_rho, harmonic_gradient, harmonic_weights
from .constraints import CONSTRAINTS, ConstraintSpec, constraint_spec, register_constraint
from .multipliers import ConstantMultiplier, IPOBarrier, LagrangeMultiplier, Multiplier, PIDLagrangeMultiplier
from .objectives import LagrangianPPOLoss, LagrangianSACLoss, finished_episode_cost
from .optim import HarmonicGradientOptimizerWrapper

__version__ = "0.1.0"

__all__ = [
    "CONSTRAINTS",
    "ConstantMultiplier",
    "ConstraintSpec",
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
