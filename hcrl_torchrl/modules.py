"""Network builders for the paper's agents (Table 8: 3 x 256 GELU MLPs), as standard TorchRL modules.

``make_sac_models`` returns a tanh-Gaussian ProbabilisticActor and reward / cost critics that read
``observation`` and ``action``; with ``distributional=True`` the critics are DSAC-T Gaussian return critics
writing a mean and a std (softplus). ``make_ppo_models`` returns a tanh-Gaussian actor and reward / cost
state-value critics. Any TorchRL modules with the same keys work with the losses just as well.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator

from .validation import check_choice

__all__ = ["GaussianParams", "make_ppo_models", "make_sac_models"]


class GaussianParams(nn.Module):
    """Split the last dimension into (loc, scale): scale = exp(clamp(log_std)) or softplus(raw)."""

    def __init__(self, scale_mapping: str = "exp", log_std_bounds: tuple[float, float] = (-20.0, 0.5)) -> None:
        super().__init__()
        self.scale_mapping = check_choice("scale_mapping", scale_mapping, ("exp", "softplus"))
        self.log_std_bounds = log_std_bounds

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc, raw = x.chunk(2, -1)
        if self.scale_mapping == "exp":
            return loc, raw.clamp(*self.log_std_bounds).exp()
        return loc, nn.functional.softplus(raw)


class _MLPHead(nn.Module):
    """An MLP over the concatenated inputs followed by a head (e.g. GaussianParams)."""

    def __init__(self, mlp: MLP, head: nn.Module) -> None:
        super().__init__()
        self.mlp, self.head = mlp, head

    def forward(self, *inputs: torch.Tensor):
        return self.head(self.mlp(*inputs))


def _mlp(in_features: int, out_features: int, num_cells: Sequence[int], activation) -> MLP:
    return MLP(in_features=in_features, out_features=out_features, num_cells=list(num_cells),
               activation_class=activation)


def _actor(obs_dim, action_dim, num_cells, activation, low, high, obs_key) -> ProbabilisticActor:
    net = nn.Sequential(_mlp(obs_dim, 2 * action_dim, num_cells, activation), GaussianParams("exp"))
    module = TensorDictModule(net, in_keys=[obs_key], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module, in_keys=["loc", "scale"], out_keys=["action"], distribution_class=TanhNormal,
        distribution_kwargs={"low": low, "high": high}, return_log_prob=True,
    )


def make_sac_models(obs_dim: int, action_dim: int, *, num_cells: Sequence[int] = (256, 256, 256),
                    activation=nn.GELU, distributional: bool = True, low: float = -1.0, high: float = 1.0,
                    obs_key="observation"):
    """(actor, reward critic, cost critic) for :class:`~hcrl_torchrl.objectives.LagrangianSACLoss`."""

    def critic(prefix: str):
        keys = [f"state_action_{prefix}value"] + ([f"state_action_{prefix}value_std"] if distributional else [])
        net = _mlp(obs_dim + action_dim, 2 if distributional else 1, num_cells, activation)
        if distributional:
            net = _MLPHead(net, GaussianParams("softplus"))
        return ValueOperator(net, in_keys=[obs_key, "action"], out_keys=keys)

    return _actor(obs_dim, action_dim, num_cells, activation, low, high, obs_key), critic(""), critic("cost_")


def make_ppo_models(obs_dim: int, action_dim: int, *, num_cells: Sequence[int] = (256, 256, 256),
                    activation=nn.GELU, low: float = -1.0, high: float = 1.0, obs_key="observation"):
    """(actor, reward value critic, cost value critic) for :class:`~hcrl_torchrl.objectives.LagrangianPPOLoss`."""

    def critic(out_key: str):
        return ValueOperator(_mlp(obs_dim, 1, num_cells, activation), in_keys=[obs_key], out_keys=[out_key])

    return (_actor(obs_dim, action_dim, num_cells, activation, low, high, obs_key),
            critic("state_value"), critic("state_cost_value"))
