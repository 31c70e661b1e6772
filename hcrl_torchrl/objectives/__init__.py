"""TensorDict loss modules: Lagrangian SAC (DSAC-T critic) and Lagrangian PPO."""

from .common import LagrangianMixin
from .ppo import LagrangianPPOLoss
from .sac import LagrangianSACLoss, dsac_t_critic_surrogate

__all__ = ["LagrangianMixin", "LagrangianPPOLoss", "LagrangianSACLoss", "dsac_t_critic_surrogate"]
