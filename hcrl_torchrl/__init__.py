"""hcrl_torchrl: Harmonic Constrained RL (HCRL) for TorchRL."""

from .harmonic import HarmonicStats, adaptive_rho, harmonic_gradient, harmonic_weights
from .multipliers import ConstantMultiplier, LagrangeMultiplier, PIDLagrangeMultiplier
from .objectives import LagrangianPPOLoss, LagrangianSACLoss, finished_episode_cost
from .optim import HarmonicGradientOptimizerWrapper

__version__ = "0.1.0"

__all__ = [
    "ConstantMultiplier",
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
