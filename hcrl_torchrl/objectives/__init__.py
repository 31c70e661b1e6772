"""TensorDict loss modules: Lagrangian SAC (DSAC-T critic) and Lagrangian PPO."""

from .common import LagrangianMixin, finished_episode_cost
from .ppo import LagrangianPPOLoss
from .sac import LagrangianSACLoss, dsac_t_critic_surrogate

__all__ = ["LagrangianMixin", "LagrangianPPOLoss", "LagrangianSACLoss", "dsac_t_critic_surrogate",
           "finished_episode_cost"]
