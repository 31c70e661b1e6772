"""``LagrangianPPOLoss``: PPO-Lag on TorchRL's ClipPPOLoss (the backbone of PPO-HLag)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule, dispatch
from tensordict.utils import NestedKey
from torch import Tensor
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.utils import _clip_value_loss, distance_loss
from torchrl.objectives.value import GAE

from .common import LagrangianMixin

__all__ = ["LagrangianPPOLoss"]

_COST_ADV_NORM = ("center", "standardize", "none")


class LagrangianPPOLoss(LagrangianMixin, ClipPPOLoss):
    """Clipped PPO with a cost critic and a cost surrogate, one loss entry per objective.

    * ``loss_objective``: the clipped reward surrogate -E[min(r A, clip(r) A)] (TorchRL's ClipPPOLoss): g_r;
    * ``loss_objective_cost``: the *unscaled* cost surrogate E[max(r A_c, clip(r) A_c)], whose gradient is
      g_c. The max is the pessimistic clip for a quantity that is minimised (it never credits the policy
      for a cost decrease beyond the trust region);
    * ``loss_critic``, ``loss_critic_cost``: reward and cost value losses (``clip_value`` applies to both);
    * ``loss_entropy``: TorchRL's entropy bonus.

    The cost advantage is TorchRL's :class:`~torchrl.objectives.value.GAE` on the cost keys with its own
    ``cost_gamma`` and ``cost_lmbda``, computed in ``forward`` when ``cost_advantage`` is absent (as the reward
    advantage is). ``normalize_cost_advantage="center"`` (default) subtracts the batch mean but does not
    rescale: rescaling by the std would change the effective weight of the cost term relative to lambda from
    batch to batch (Ray et al. 2019 and OmniSafe centre the cost advantage for the same reason).

    Entries ``lagrange`` (the lambda used) and ``cost_estimate`` (the batch mean of the cost value target, the
    discounted cost-to-go of the visited states), plus TorchRL's usual PPO diagnostics. With
    :class:`~hcrl_torchrl.HarmonicGradientOptimizerWrapper` pass ``reward_key="loss_objective"`` and
    ``cost_key="loss_objective_cost"``.

    Example:
        >>> from hcrl_torchrl.modules import make_ppo_models
        >>> from hcrl_torchrl import LagrangeMultiplier
        >>> actor, critic, cost_critic = make_ppo_models(obs_dim=3, action_dim=2, num_cells=(32,))
        >>> loss = LagrangianPPOLoss(actor, critic, cost_critic, multiplier=LagrangeMultiplier())
        >>> loss.make_value_estimator(gamma=0.99, lmbda=0.95)
        >>> T = 16
        >>> td = TensorDict({"observation": torch.randn(T, 3), "action": torch.rand(T, 2) * 2 - 1,
        ...     "action_log_prob": torch.randn(T),
        ...     "next": {"observation": torch.randn(T, 3), "reward": torch.randn(T, 1),
        ...              "cost": torch.rand(T, 1), "done": torch.zeros(T, 1, dtype=torch.bool),
        ...              "terminated": torch.zeros(T, 1, dtype=torch.bool)}}, [T])
        >>> out = loss(td)
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_critic', 'loss_critic_cost', 'loss_entropy', 'loss_objective', 'loss_objective_cost']
    """

    @dataclass
    class _AcceptedKeys(ClipPPOLoss._AcceptedKeys):
        """ClipPPOLoss's keys plus the cost ones."""

        cost: NestedKey = "cost"
        cost_advantage: NestedKey = "cost_advantage"
        cost_value_target: NestedKey = "cost_value_target"
        cost_value: NestedKey = "state_cost_value"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    reward_objective_key = "loss_objective"
    cost_objective_key = "loss_objective_cost"

    cost_critic_network: TensorDictModule
    cost_critic_network_params: TensorDictParams
    target_cost_critic_network_params: TensorDictParams

    def __init__(
        self,
        actor_network,
        critic_network,
        cost_critic_network,
        *,
        multiplier,
        cost_limit: float = 0.0,
        cost_gamma: float = 0.99,
        cost_lmbda: float = 0.95,
        normalize_cost_advantage: str = "center",
        **kwargs,
    ) -> None:
        if normalize_cost_advantage not in _COST_ADV_NORM:
            raise ValueError(f"normalize_cost_advantage must be one of {_COST_ADV_NORM}, got {normalize_cost_advantage!r}")
        for name, value in (("cost_gamma", cost_gamma), ("cost_lmbda", cost_lmbda)):
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {value!r}")
        if kwargs.get("functional", True) is False:
            raise ValueError("LagrangianPPOLoss needs functional=True (the cost critic is functionalised)")
        super().__init__(actor_network, critic_network, **kwargs)
        self._init_lagrangian(multiplier, cost_limit)
        self.convert_to_functional(cost_critic_network, "cost_critic_network")
        self.normalize_cost_advantage = normalize_cost_advantage
        self.cost_value_estimator = GAE(gamma=cost_gamma, lmbda=cost_lmbda, value_network=cost_critic_network,
                                        differentiable=False)
        self._forward_cost_estimator_keys()

    def _forward_cost_estimator_keys(self) -> None:
        keys = self.tensor_keys
        self.cost_value_estimator.set_keys(reward=keys.cost, value=keys.cost_value, advantage=keys.cost_advantage,
                                           value_target=keys.cost_value_target, done=keys.done,
                                           terminated=keys.terminated)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        super()._forward_value_estimator_keys(**kwargs)
        if getattr(self, "cost_value_estimator", None) is not None:
            self._forward_cost_estimator_keys()

    @property
    def out_keys(self):
        return [*super().out_keys, "loss_objective_cost", "loss_critic_cost", "lagrange", "cost_estimate"]

    @out_keys.setter
    def out_keys(self, values):
        self._out_keys = values

    def _cost_advantage(self, tensordict: TensorDictBase) -> Tensor:
        keys = self.tensor_keys
        advantage = tensordict.get(keys.cost_advantage, None)
        if advantage is None:
            self.cost_value_estimator(tensordict, params=self.cost_critic_network_params.detach(),
                                      target_params=self.target_cost_critic_network_params)
            advantage = tensordict.get(keys.cost_advantage)
        if self.normalize_cost_advantage == "none" or advantage.numel() < 2:
            return advantage
        advantage = advantage - advantage.mean()
        if self.normalize_cost_advantage == "standardize":
            advantage = advantage / advantage.std().clamp_min(1e-4)
        return advantage

    def loss_critic_cost(self, tensordict: TensorDictBase) -> Tensor:
        """Cost value loss (times ``critic_coeff``), value-clipped like the reward critic when ``clip_value``."""
        keys = self.tensor_keys
        target = tensordict.get(keys.cost_value_target)
        old_value = tensordict.get(keys.cost_value, None) if self.clip_value else None
        with self.cost_critic_network_params.to_module(self.cost_critic_network, preserve_module_state=False):
            value = self.cost_critic_network(tensordict.select(*self.cost_critic_network.in_keys, strict=False))
        value = value.get(keys.cost_value)
        loss = distance_loss(target, value, loss_function=self.loss_critic_type)
        if old_value is not None:
            loss, _ = _clip_value_loss(old_value, value, self.clip_value, target, loss, self.loss_critic_type)
        coeff = self.critic_coeff if self.critic_coeff is not None else 1.0
        return coeff * loss

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict = tensordict.clone(False)
        keys = self.tensor_keys
        advantage = tensordict.get(keys.advantage, None)
        update_norm = advantage is None
        if advantage is None:
            self.value_estimator(tensordict, params=self._cached_critic_network_params_detached,
                                 target_params=self.target_critic_network_params)
            advantage = tensordict.get(keys.advantage)
        advantage = self._maybe_normalize_advantage(advantage, tensordict, update_norm=update_norm)
        cost_advantage = self._cost_advantage(tensordict)

        log_weight, dist, kl_approx, log_is_weight = self._log_weight(tensordict, adv_shape=advantage.shape[:-1])
        if log_weight.shape != advantage.shape:
            log_weight = log_weight.reshape(advantage.shape)
            log_is_weight = None if log_is_weight is None else log_is_weight.reshape(advantage.shape)
        log_behav = log_weight if log_is_weight is None else log_weight + log_is_weight
        ratio = log_behav.exp()
        log_clipped = log_weight.clamp(*self._clip_bounds)
        clip_fraction = (log_clipped != log_weight).to(log_weight.dtype).mean()
        ratio_clipped = (log_clipped if log_is_weight is None else log_clipped + log_is_weight).exp()

        gain = torch.minimum(ratio * advantage, ratio_clipped * advantage)
        cost_gain = torch.maximum(ratio * cost_advantage, ratio_clipped * cost_advantage)
        with torch.no_grad():
            lw = log_behav.reshape(log_behav.shape[0], -1)[:, 0]
            ess = (2 * lw.logsumexp(0) - (2 * lw).logsumexp(0)).exp() / lw.shape[0]
        out = {
            "loss_objective": -gain,
            "loss_objective_cost": cost_gain,
            "clip_fraction": clip_fraction,
            "kl_approx": kl_approx.detach().mean(),
            "ESS": ess,
            "max_ratio": ratio.detach().max(),
            "mean_ratio": ratio.detach().mean(),
        }
        if self.entropy_bonus:
            entropy = self._get_entropy(dist, adv_shape=advantage.shape[:-1])
            out["entropy"] = entropy.detach().mean()
            out["loss_entropy"] = self._weighted_loss_entropy(entropy)
        if self._has_critic:
            loss_critic, value_clip_fraction, explained_variance = self.loss_critic(tensordict)
            out["loss_critic"] = loss_critic
            if value_clip_fraction is not None:
                out["value_clip_fraction"] = value_clip_fraction
            if explained_variance is not None:
                out["explained_variance"] = explained_variance
        out["loss_critic_cost"] = self.loss_critic_cost(tensordict)
        out = {k: (self._reduce_loss(v, tensordict).squeeze(-1) if k.startswith("loss_") else v)
               for k, v in out.items()}
        out["lagrange"] = self._lagrange(out["loss_objective"])
        out["cost_estimate"] = tensordict.get(keys.cost_value_target).detach().mean()
        td_out = TensorDict(out, batch_size=[])
        self._clear_weakrefs(tensordict, td_out, "actor_network_params", "critic_network_params",
                             "cost_critic_network_params", "target_actor_network_params",
                             "target_critic_network_params", "target_cost_critic_network_params")
        return td_out
