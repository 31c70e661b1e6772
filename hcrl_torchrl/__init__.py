"""hcrl_torchrl: Harmonic Constrained RL (HCRL) for TorchRL."""

from .harmonic import HarmonicStats, adaptive_rho, harmonic_gradient, harmonic_weights
from .multipliers import LagrangeMultiplier, PIDLagrangeMultiplier
from .objectives import LagrangianPPOLoss, LagrangianSACLoss
from .optim import HarmonicGradientOptimizerWrapper

__version__ = "0.1.0"

__all__ = [
    "HarmonicGradientOptimizerWrapper",
    "HarmonicStats",
    "LagrangeMultiplier",
    "LagrangianPPOLoss",
    "LagrangianSACLoss",
    "PIDLagrangeMultiplier",
    "adaptive_rho",
    "harmonic_gradient",
    "harmonic_weights",
]
