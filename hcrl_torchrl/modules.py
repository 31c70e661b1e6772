"""Network builders for the paper's agents (Table 8: 3 x 256 GELU MLPs), as standard TorchRL modules.

``make_sac_models`` returns a tanh-Gaussian ProbabilisticActor and reward / cost critics that read
``observation`` and ``action``; with ``distributional=True`` the critics are DSAC-T Gaussian return critics
writing a mean and a std (softplus). ``make_ppo_models`` returns a tanh-Gaussian actor and reward / cost
state-value critics. Any TorchRL modules with the same keys work with the losses just as well.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torch import nn
from torchrl.envs.utils import ExplorationType, exploration_type
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator

from .validation import check_choice

__all__ = ["ACTIVATIONS", "GaussianParams", "TanhNormalSampler", "make_ppo_models", "make_sac_models",
           "tanh_normal_parts", "tanh_normal_rsample"]

#: the hidden-layer activations the configs name (``agent.activation``); GELU is the paper's
ACTIVATIONS = {"gelu": nn.GELU, "tanh": nn.Tanh, "relu": nn.ReLU}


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


def tanh_normal_rsample(loc: torch.Tensor, scale: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(action, log-probability) of one reparametrised draw of TorchRL's ``TanhNormal(loc, scale)`` on [-1, 1]:
    the arithmetic of its ``rsample_and_log_prob`` (the log-probability from the pre-tanh draw, with
    TorchRL's safe tanh), differentiable in ``loc`` and ``scale``."""
    preimage = loc + torch.empty(loc.shape, dtype=loc.dtype, device=loc.device).normal_() * scale
    lim = 1.0 - torch.finfo(preimage.dtype).resolution
    action = preimage.tanh().clamp(-lim, lim)  # TorchRL's safe tanh
    log_normal = -((preimage - loc) ** 2) / (2 * scale ** 2) - scale.log() - math.log(math.sqrt(2 * math.pi))
    log_det = 2.0 * (math.log(2.0) - preimage - nn.functional.softplus(-2.0 * preimage))
    return action, log_normal.sum(-1) - log_det.sum(-1)


def tanh_normal_parts(actor) -> tuple[nn.Module, str] | None:
    """(network, observation key) of an actor whose draw :func:`tanh_normal_rsample` computes: a
    ProbabilisticActor of one TensorDictModule reading one key and writing (loc, scale), then a TanhNormal on
    [-1, 1] with TorchRL's safe tanh and no ``tanh_loc``. None for any other actor (its own distribution
    must be used)."""
    modules = getattr(actor, "module", None)
    if not isinstance(actor, ProbabilisticActor) or not isinstance(modules, nn.ModuleList) or len(modules) != 2:
        return None
    params, probabilistic = modules
    if type(params) is not TensorDictModule or len(params.in_keys) != 1 or len(params.out_keys) != 2:
        return None
    kwargs = probabilistic.distribution_kwargs or {}
    if (probabilistic.distribution_class is not TanhNormal or kwargs.get("low", -1.0) != -1.0
            or kwargs.get("high", 1.0) != 1.0 or kwargs.get("tanh_loc", False) or not kwargs.get("safe_tanh", True)
            or kwargs.get("event_dims", 1) != 1
            or dict(zip(probabilistic.dist_keys, probabilistic.in_keys)) != dict(zip(("loc", "scale"), params.out_keys))):
        return None
    return params.module, params.in_keys[0]


class TanhNormalSampler(TensorDictModuleBase):
    """The exploration forward of an actor built by :func:`make_sac_models` / :func:`make_ppo_models`, without
    TorchRL's distribution objects: the same network and parameters, the same random draw and the same
    arithmetic as ``TanhNormal.rsample_and_log_prob`` (bit-for-bit equal ``loc``, ``scale``, ``action`` and
    ``action_log_prob``; tests/test_objectives.py), at a fraction of the per-call cost that dominates
    collection at batch 1. For exploration types other than RANDOM, and for actors of another shape
    (:func:`tanh_normal_parts`), it calls the actor itself. Pass it to the collector; keep the actor for the
    losses.
    """

    def __init__(self, actor: ProbabilisticActor) -> None:
        super().__init__()
        self.actor = actor
        self.in_keys, self.out_keys = list(actor.in_keys), list(actor.out_keys)
        parts = tanh_normal_parts(actor)
        self.fast = parts is not None
        if self.fast:
            params, probabilistic = actor.module
            self.net, self.in_keys = parts[0], [parts[1]]
            self._loc_key, self._scale_key = params.out_keys
            self._action_key, self._log_prob_key = probabilistic.out_keys[0], probabilistic.log_prob_key

    def forward(self, tensordict):
        if not self.fast or exploration_type() != ExplorationType.RANDOM:
            return self.actor(tensordict)
        loc, scale = self.net(tensordict.get(self.in_keys[0]))
        action, log_prob = tanh_normal_rsample(loc, scale)
        tensordict.set(self._loc_key, loc)
        tensordict.set(self._scale_key, scale)
        tensordict.set(self._action_key, action)
        tensordict.set(self._log_prob_key, log_prob)
        return tensordict
