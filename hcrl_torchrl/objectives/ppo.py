"""``LagrangianPPOLoss``: PPO-Lag on TorchRL's ClipPPOLoss (the backbone of PPO-HLag)."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase, TensorDictParams, is_tensor_collection
from tensordict.nn import TensorDictModule, dispatch
from tensordict.utils import NestedKey
from torch import Tensor
from torchrl.objectives import ClipPPOLoss, PPOLoss
from torchrl.objectives.utils import _cache_values, distance_loss
from torchrl.objectives.value import GAE

from ..fastpath import UpstreamPin, decide
from ..validation import check_choice, check_number
from .common import LagrangianMixin

__all__ = ["CLIP_PPO_PIN", "LagrangianPPOLoss"]

#: what the shared actor forward relies on: ClipPPOLoss.forward asks PPOLoss._get_cur_log_prob for the current
#: policy's log-probability of the input's own action tensor
CLIP_PPO_PIN = UpstreamPin("TorchRL's ClipPPOLoss.forward and PPOLoss._get_cur_log_prob",
                           lambda: [ClipPPOLoss.forward, PPOLoss._get_cur_log_prob], {"5559e6ca0c308beb"}, "torchrl 0.15.0")

_COST_ADV_NORM = ("center", "standardize", "none")
# ClipPPOLoss options whose reward surrogate the cost surrogate below does not reproduce
_UNSUPPORTED = {
    "delay_actor": "a proximal (target) policy",
    "max_importance_ratio": "a capped importance ratio",
}


class LagrangianPPOLoss(LagrangianMixin, ClipPPOLoss):
    """Clipped PPO with a cost critic and a cost surrogate, one loss entry per objective.

    The reward side *is* TorchRL's :class:`~torchrl.objectives.ClipPPOLoss` (``forward`` calls it, so
    ``loss_objective``, ``loss_entropy``, ``loss_critic`` and the diagnostics are ClipPPOLoss's, bit for bit);
    the loss adds

    * ``loss_objective_penalty``: lambda times the cost surrogate (lambda detached), the Lagrangian's cost
      term, so that the sum of every ``loss_*`` entry is the plain Lagrangian objective (TorchRL's convention);
    * ``objective_cost`` (no ``loss_`` prefix: not in that sum): the *unscaled* cost surrogate
      E[max(r A_c, clip(r) A_c)], whose gradient is g_c. The max is the pessimistic clip for a quantity that is minimised (no credit for a cost decrease
      beyond the trust region); r is the same ratio pi / pi_old, from the policy's public ``get_dist``
      (one actor forward and one log-probability serve both surrogates: ClipPPOLoss's hook
      ``_get_cur_log_prob`` returns them);
    * ``loss_critic_cost``: the cost value loss (``clip_value`` and ``critic_coeff`` apply as to the reward);
    * ``lagrange`` (the lambda used) and ``discounted_cost_estimate`` (the batch mean of the cost value
      target, the *discounted* cost-to-go of the visited states: a diagnostic, not the J_c that
      :meth:`update_multiplier` takes).

    **Advantages.** As in TorchRL's PPO scripts, compute them once on the whole collected batch, before it is
    split into minibatches: :meth:`compute_advantages` writes the reward GAE (``advantage``,
    ``value_target``, ``state_value``) and the cost GAE (``cost_advantage``, ``cost_value_target``,
    ``state_cost_value``, with ``cost_gamma`` / ``cost_lmbda``). ``forward`` on a tensordict that holds one
    advantage but not the other raises (a cost GAE computed on a shuffled minibatch is wrong without any
    error); with neither, both are computed on the tensordict given, as ClipPPOLoss does for the reward.
    ``normalize_cost_advantage="center"`` (default) subtracts the minibatch mean but does not rescale:
    rescaling by the std would change the weight of the cost term relative to lambda from batch to batch
    (Ray et al. 2019 and OmniSafe centre the cost advantage for the same reason).

    **functional.** As for ClipPPOLoss: ``True`` (default) keeps each network's parameters as functional
    ``*_network_params``; ``functional=False`` uses the modules as they are (what DDP/FSDP-wrapped networks
    need, and cheaper on the CPU: no parameter swap per forward). The cost critic follows the same setting.
    A state dict saved with either setting loads into the other; :meth:`network_parameters` gives a network's
    parameters (for an optimizer) in the same order under both.

    With :class:`~hcrl_torchrl.HarmonicGradientOptimizerWrapper` pass
    ``reward_key=["loss_objective", "loss_entropy"]`` (the entropy bonus is part of g_r) and
    ``cost_key="objective_cost"`` (``loss.harmonic_keys`` holds both).

    Example:
        >>> from tensordict import TensorDict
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
        >>> td = loss.compute_advantages(td)   # on the whole batch, before minibatching
        >>> out = loss(td[:8])
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_critic', 'loss_critic_cost', 'loss_entropy', 'loss_objective', 'loss_objective_penalty']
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
    supports_vector_costs = True
    cost_objective_key = "objective_cost"
    penalty_key = "loss_objective_penalty"

    @property
    def reward_objective_keys(self) -> list[str]:
        """The entries summed into the reward objective (g_r): the surrogate and, with the bonus, the entropy."""
        return ["loss_objective"] + (["loss_entropy"] if self.entropy_bonus else [])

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
        check_choice("normalize_cost_advantage", normalize_cost_advantage, _COST_ADV_NORM)
        for name, value in (("cost_gamma", cost_gamma), ("cost_lmbda", cost_lmbda)):
            check_number(name, value, low=0.0, high=1.0, type_error=ValueError)
        for name, what in _UNSUPPORTED.items():
            if kwargs.get(name) not in (None, False):
                raise ValueError(f"LagrangianPPOLoss does not support {name}={kwargs[name]!r} ({what}): the cost "
                                 "surrogate uses the behaviour policy's ratio")
        if critic_network is None or cost_critic_network is None:
            raise ValueError("LagrangianPPOLoss needs both a reward critic and a cost critic")
        super().__init__(actor_network, critic_network, **kwargs)
        self._init_lagrangian(multiplier, cost_limit)
        # one actor forward for both surrogates: ClipPPOLoss's _get_cur_log_prob hook returns forward's (policy_sharing
        # says whether, and why not); one (actor inputs, action, dist, log-prob) entry per forward in progress
        self.policy_sharing = decide("LagrangianPPOLoss one actor forward for both surrogates", CLIP_PPO_PIN.mismatch)
        self._shared_policies: list[tuple] = []
        if self.functional:  # like the reward critic: functionalised, or the module itself (functional=False)
            self.convert_to_functional(cost_critic_network, "cost_critic_network")
        else:
            self.cost_critic_network = cost_critic_network
            self.cost_critic_network_params = self.target_cost_critic_network_params = None
        self._register_load_state_dict_pre_hook(self._keys_of_the_other_layout)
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

    _NETWORKS = ("actor_network", "critic_network", "cost_critic_network")

    def _keys_of_the_other_layout(self, state_dict, prefix, *args) -> None:
        """Load a state dict saved with the other ``functional`` setting: a functional loss keeps the parameters
        of network ``X`` under ``X_params.``, a non-functional one under ``X.``; the tensors are the same."""
        for name in self._NETWORKS:
            old, new = (f"{prefix}{name}.", f"{prefix}{name}_params.")
            if not self.functional:
                old, new = new, old
            for key in [k for k in state_dict if k.startswith(old)]:
                state_dict[new + key[len(old):]] = state_dict.pop(key)

    def network_parameters(self, name: str) -> list[torch.nn.Parameter]:
        """The trainable parameters of network ``name`` ("actor_network", "critic_network",
        "cost_critic_network"), in the same order whether the loss is functional or not."""
        if name not in self._NETWORKS:
            raise ValueError(f"network must be one of {self._NETWORKS}, got {name!r}")
        params = getattr(self, f"{name}_params").values(True, True) if self.functional else getattr(self, name).parameters()
        return [p for p in params if p.requires_grad]

    def _params_in(self, name: str):
        """Context in which network ``name`` runs with the loss's parameters (nothing to do when not functional)."""
        if not self.functional:
            return contextlib.nullcontext()
        return getattr(self, f"{name}_params").to_module(getattr(self, name), preserve_module_state=False)

    @property
    def out_keys(self):
        return [*super().out_keys, "loss_objective_penalty", "objective_cost", "loss_critic_cost", "lagrange", "discounted_cost_estimate"]

    @out_keys.setter
    def out_keys(self, values):
        self._out_keys = values

    # --- advantages -------------------------------------------------------------------------------------
    @torch.no_grad()
    def compute_advantages(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Reward and cost GAE (advantages, value targets, values) written into ``tensordict`` and returned.

        Call it on the whole collected batch ([envs, time] or [time]) before splitting it into minibatches,
        as TorchRL's PPO scripts call their ``GAE`` module.
        """
        self.value_estimator(tensordict, params=self._cached_critic_network_params_detached,
                             target_params=self.target_critic_network_params)
        self._cost_gae(tensordict)
        return tensordict

    @torch.no_grad()
    def _cost_gae(self, tensordict: TensorDictBase) -> None:
        """The cost GAE; with K costs, on each of the K columns (TorchRL's GAE takes done flags of the cost's shape:
        they are broadcast to K columns in a shallow copy, whose outputs are written back)."""
        params = dict(params=self._cached_cost_critic_network_params_detached,
                      target_params=self.target_cost_critic_network_params)
        if self.num_costs == 1:
            self.cost_value_estimator(tensordict, **params)
            return
        keys, shape = self.tensor_keys, (*tensordict.batch_size, self.num_costs)
        view = tensordict.copy()  # shallow: the same tensors, entries set here stay in the copy
        for key in (keys.done, keys.terminated):
            flag = view.get(("next", key), None)
            if flag is not None:
                view.set(("next", key), flag.expand(shape))
        self.cost_value_estimator(view, **params)
        for key in (keys.cost_advantage, keys.cost_value_target, keys.cost_value):
            tensordict.set(key, view.get(key))

    @property
    @_cache_values
    def _cached_cost_critic_network_params_detached(self):
        """The cost critic's detached parameters, as ClipPPOLoss caches the reward critic's (None when not
        functional: the module runs with its own)."""
        return self.cost_critic_network_params.detach() if self.functional else None

    def _check_advantages(self, tensordict: TensorDictBase) -> bool:
        """Whether both advantages are present; raises when exactly one is."""
        keys = self.tensor_keys
        present = {name: tensordict.get(key, None) is not None
                   for name, key in (("advantage", keys.advantage), ("cost_advantage", keys.cost_advantage))}
        if present["advantage"] != present["cost_advantage"]:
            have, lack = ("advantage", "cost_advantage") if present["advantage"] else ("cost_advantage", "advantage")
            raise KeyError(
                f"the input holds {getattr(keys, have)!r} but not {getattr(keys, lack)!r}: LagrangianPPOLoss does "
                "not compute one advantage on what may be a shuffled minibatch while the other came from the whole "
                "batch. Call loss.compute_advantages(data) on the collected batch before splitting it: it writes "
                "both (reward and cost GAE)"
            )
        return present["advantage"]

    def _normalized_cost_advantage(self, tensordict: TensorDictBase) -> Tensor:
        """The cost advantage centred (or standardised) over the minibatch, per cost with K costs."""
        advantage = tensordict.get(self.tensor_keys.cost_advantage)
        if self.normalize_cost_advantage == "none" or advantage.numel() < 2 * self.num_costs:
            return advantage
        if self.num_costs == 1:
            advantage = advantage - advantage.mean()
            if self.normalize_cost_advantage == "standardize":
                advantage = advantage / advantage.std().clamp_min(1e-4)
            return advantage
        columns = advantage.reshape(-1, self.num_costs)
        advantage = advantage - columns.mean(0)
        if self.normalize_cost_advantage == "standardize":
            advantage = advantage / columns.std(0).clamp_min(1e-4)
        return advantage

    # --- the cost side ----------------------------------------------------------------------------------
    def _ratio_bounds(self) -> tuple[Tensor, Tensor]:
        """log(1 - eps_low), log(1 + eps_high): ClipPPOLoss's clip range (symmetric or asymmetric)."""
        low = getattr(self, "clip_epsilon_low", None)
        high = getattr(self, "clip_epsilon_high", None)
        if low is None or high is None:
            low = high = self.clip_epsilon
        return (-low).log1p(), high.log1p()

    def _policy(self, tensordict: TensorDictBase):
        """The current policy's distribution at the states of ``tensordict`` (with grad to the actor)."""
        with self._params_in("actor_network"):
            return self.actor_network.get_dist(tensordict)

    def _get_cur_log_prob(self, tensordict: TensorDictBase, params: TensorDictParams | None = None):
        """ClipPPOLoss's hook for the current policy's log-probability of the actions (and its distribution).
        While a :meth:`forward` runs, a call on its tensordict (the same action and actor-input tensors, the
        current parameters; a shallow copy holds the same tensors) returns what that ``forward`` computed: both
        surrogates share one actor forward and one log-probability. Any other call (other tensors, a clone,
        other parameters) computes as ClipPPOLoss does; nested forwards each find their own entry."""
        if params is None:
            action = tensordict.get(self.tensor_keys.action, None)
            for inputs, shared_action, dist, log_prob in reversed(self._shared_policies):
                if action is shared_action and all(tensordict.get(k, None) is v for k, v in inputs.items()):
                    return log_prob, dist, False
        return super()._get_cur_log_prob(tensordict, params)

    @contextlib.contextmanager
    def sharing_policy(self, tensordict: TensorDictBase, dist, log_prob: Tensor):
        """Within the block, :meth:`_get_cur_log_prob` on ``tensordict``'s tensors returns ``(log_prob, dist)``
        instead of a second actor forward (scoped to the block, re-entrant)."""
        inputs = {key: tensordict.get(key, None) for key in self.actor_network.in_keys}
        self._shared_policies.append((inputs, tensordict.get(self.tensor_keys.action), dist, log_prob))
        try:
            yield
        finally:
            self._shared_policies.pop()

    def cost_objective(self, tensordict: TensorDictBase, dist=None, log_prob: Tensor | None = None) -> Tensor:
        """Per-sample cost surrogate max(r A_c, clip(r) A_c), r = pi(a|s) / pi_old(a|s) with grad (``dist``: the
        current policy at these states, ``log_prob``: its log-probability of the actions, if already computed)."""
        keys = self.tensor_keys
        cost_advantage = self._normalized_cost_advantage(tensordict)
        old_log_prob = tensordict.get(keys.sample_log_prob, None)
        if old_log_prob is None:
            raise KeyError(f"the input holds no {keys.sample_log_prob!r} (the collector's log-probability of the "
                           "action; the actor must be built with return_log_prob=True)")
        if log_prob is None:
            dist = self._policy(tensordict) if dist is None else dist
            log_prob = dist.log_prob(tensordict.get(keys.action))
        if is_tensor_collection(log_prob):
            raise NotImplementedError("LagrangianPPOLoss supports a single action head (not a composite distribution)")
        log_weight = (log_prob - old_log_prob.detach()).reshape(*cost_advantage.shape[:-1], 1)  # one per sample
        low, high = self._ratio_bounds()
        ratio, ratio_clipped = log_weight.exp(), log_weight.clamp(low, high).exp()
        return torch.maximum(ratio * cost_advantage, ratio_clipped * cost_advantage)

    def loss_critic_cost(self, tensordict: TensorDictBase) -> Tensor:
        """Reduced cost value loss (times ``critic_coeff``), value-clipped like the reward critic when
        ``clip_value``."""
        keys = self.tensor_keys
        target = tensordict.get(keys.cost_value_target)
        with self._params_in("cost_critic_network"):
            value = self.cost_critic_network(tensordict.select(*self.cost_critic_network.in_keys, strict=False))
        value = value.get(keys.cost_value)
        loss = distance_loss(target, value, loss_function=self.loss_critic_type)
        old_value = tensordict.get(keys.cost_value, None) if self.clip_value is not None else None
        if old_value is not None:  # PPO's value clipping: the worse of the raw and the clipped prediction
            clipped = old_value + (value - old_value).clamp(-self.clip_value, self.clip_value)
            loss = torch.maximum(loss, distance_loss(target, clipped, loss_function=self.loss_critic_type))
        coeff = self.critic_coeff if self.critic_coeff is not None else 1.0
        return self._reduce_loss(coeff * loss, tensordict).squeeze(-1)

    def _reduce_columns(self, per_sample: Tensor, tensordict: TensorDictBase) -> Tensor:
        """The K costs' per-sample entries [..., K] reduced over the samples as ``_reduce_loss`` reduces one: (K,)."""
        return torch.stack([self._reduce_loss(per_sample[..., k:k + 1], tensordict).reshape(())
                            for k in range(self.num_costs)])

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._watch_parameters()
        tensordict = tensordict.clone(False)
        if not self._check_advantages(tensordict):
            self._cost_gae(tensordict)  # neither given: the cost GAE on this tensordict, as the parent does
        dist = self._policy(tensordict)
        action = tensordict.get(self.tensor_keys.action)
        log_prob = dist.log_prob(action)
        # (an action that requires grad: ClipPPOLoss refuses it, its own call raises)
        share = self.policy_sharing and not action.requires_grad
        with self.sharing_policy(tensordict, dist, log_prob) if share else contextlib.nullcontext():
            td_out = super().forward(tensordict)  # TorchRL's ClipPPOLoss: the reward side
        surrogate = self.cost_objective(tensordict, dist, log_prob)
        lagrange = self._lagrange(td_out.get("loss_objective"))
        target = tensordict.get(self.tensor_keys.cost_value_target).detach()
        if self.num_costs == 1:
            loss_cost = self._reduce_loss(surrogate, tensordict).squeeze(-1)
            td_out.set("loss_objective_penalty", lagrange * loss_cost)
            td_out.set("discounted_cost_estimate", target.mean())
        else:  # K cost objectives (K,); the penalty is sum_k lambda_k x objective k
            loss_cost = self._reduce_columns(surrogate, tensordict)
            td_out.set("loss_objective_penalty", (lagrange * loss_cost).sum())
            td_out.set("discounted_cost_estimate", target.reshape(-1, self.num_costs).mean(0))
        td_out.set("objective_cost", loss_cost)
        td_out.set("loss_critic_cost", self.loss_critic_cost(tensordict))
        td_out.set("lagrange", lagrange)
        self._clear_weakrefs(tensordict, td_out, "actor_network_params", "cost_critic_network_params",
                             "target_cost_critic_network_params")
        return td_out
