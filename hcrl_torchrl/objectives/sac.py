"""``LagrangianSACLoss``: SAC-Lag with the DSAC-T distributional critic (the backbone of DSAC-HLag)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule, dispatch
from tensordict.utils import NestedKey
from torch import Tensor
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives.common import LossModule
from torchrl.objectives.utils import ValueEstimators, _cache_values, _vmap_func, distance_loss

from ..fastpath import FastPath, decide
from ..modules import tanh_normal_decline_reason, tanh_normal_guard, tanh_normal_rsample
from ..validation import check_choice, check_number
from .common import LagrangianMixin
from .functional import EnsembleLoop, ParamSlots

__all__ = ["LagrangianSACLoss", "dsac_t_critic_surrogate"]

_CRITICS = ("dsac-t", "sac")
_COST_REDUCTIONS = ("max", "mean")
# SACLoss keywords that have no meaning here, with the reason given when one is passed
_UNSUPPORTED_SAC_KWARGS = {
    "value_network": "SAC v1's state-value network is not used (the targets are SAC v2's / DSAC-T's)",
    "delay_value": "SAC v1's state-value network is not used",
    "priority_key": "deprecated in TorchRL; use loss.set_keys(priority=...)",
    "separate_losses": "the losses are always separate: each loss_* trains only its own parameters",
    "skip_done_states": "not implemented: every next state is evaluated",
    "scalar_output_mode": "not implemented: reduction must give scalar losses",
}


def dsac_t_critic_surrogate(q: Tensor, std: Tensor, y_q: Tensor, y_z: Tensor, sigma_bar: Tensor,
                            *, epsilon: float = 0.1, clip_bound: float = 3.0) -> Tensor:
    """Per-sample surrogate whose gradient is DSAC-T's variance-adjusted critic gradient (Duan et al. 2024).

    With omega = sigma_bar^2 + epsilon and b = clip_bound * sigma_bar, the gradient with respect to the
    critic's mean ``q`` and standard deviation ``std`` is

        omega * [ -(y_q - q) / (std^2 + eps) * dq  -  (clip(y_z - q, -b, b)^2 - std^2) / (std^3 + eps) * dstd ].

    The coefficients are computed from detached values, so only ``q`` and ``std`` carry the gradient.
    ``sigma_bar`` broadcasts against ``q`` (one moving average per critic of the ensemble).
    """
    q_d, std_d = q.detach(), std.detach()
    bound = clip_bound * sigma_bar
    omega = sigma_bar.pow(2) + epsilon
    coef_q = (y_q - q_d) / (std_d.pow(2) + epsilon)
    clipped = torch.maximum(torch.minimum(y_z - q_d, bound), -bound)
    coef_std = (clipped.pow(2) - std_d.pow(2)) / (std_d.pow(3) + epsilon)
    return -omega * (coef_q * q + coef_std * std)


def _required(td: TensorDictBase, key, name: str, writer: str = "the environment") -> Tensor:
    value = td.get(key, None)
    if value is None:
        raise KeyError(f"('next', {key!r}) is missing from the input tensordict: the {name} key, written by "
                       f"{writer} (rename it with loss.set_keys({name}=...)); 'next' holds {list(td.keys())}")
    return value


def _check_discount(name: str, value) -> float:
    return check_number(name, value, low=0.0, high=1.0, type_error=ValueError)


_STD_HINT = ("DSAC-T needs a Gaussian critic writing a mean and a std, e.g. TensorDictSequential(TensorDictModule("
             "MLP(out_features=2), in_keys=['observation', 'action'], out_keys=['param']), TensorDictModule("
             "NormalParamExtractor(), in_keys=['param'], out_keys=['{mean}', '{std}'])), or critic='sac'")


def _critic_output(out: TensorDictBase, key, name: str, *, std_of=None) -> Tensor:
    """``out[key]``, or a KeyError naming the critic module, what it wrote, and the fix."""
    value = out.get(key, None)
    if value is None:
        hint = _STD_HINT.format(mean=std_of, std=key) if std_of is not None else "or rename the loss's key"
        raise KeyError(f"{name} did not write {key!r} (it wrote {list(out.keys(True, True))}); {hint} "
                       "(loss.set_keys renames the keys the loss reads)")
    return value


def _last_linear_width(module: torch.nn.Module) -> int | None:
    """The output width of the last ``nn.Linear`` of ``module`` (None without one)."""
    width = None
    for sub in module.modules():
        if isinstance(sub, torch.nn.Linear):
            width = sub.out_features
    return width


class _FastActorDraw(NamedTuple):
    """The actor's shortcut draw: its (loc, scale) ``network``, the ``observation_key`` it reads and the
    ``slots`` that bind the loss's actor parameters into it."""

    network: torch.nn.Module
    observation_key: NestedKey
    slots: ParamSlots


class LagrangianSACLoss(LagrangianMixin, LossModule):
    """SAC-Lagrangian loss with a DSAC-T (``critic="dsac-t"``) or twin-Q (``critic="sac"``) critic.

    One loss entry per objective, each training only its own parameters:

    * ``loss_actor``: E[alpha log pi(a|s) - min_j Q_j(s, a)], a ~ pi (reparametrised), critics frozen: g_r;
    * ``loss_actor_penalty``: lambda E[Qc(s, a)] on the same actions (lambda detached), the Lagrangian's cost
      term, so that the sum of every ``loss_*`` entry is the plain Lagrangian objective (TorchRL's convention,
      what its ``DefaultOptimizationStepper`` backpropagates);
    * ``actor_cost`` (no ``loss_`` prefix: not part of that sum): E[Qc(s, a)], the *unscaled* cost objective
      whose gradient is g_c, for the harmonic step; the cost ensemble is reduced pessimistically
      (``cost_reduction="max"``, default) or by its mean;
    * ``loss_qvalue``, ``loss_qvalue_cost``: the reward and cost critics;
    * ``loss_alpha``: -log alpha E[log pi + H_target].

    Entries ``lagrange`` (the lambda used), ``discounted_cost_estimate`` (E[Qc(s, pi(s))], the cost critic's
    *discounted* cost-to-go of the replayed states: a diagnostic, not the J_c that :meth:`update_multiplier`
    takes), ``alpha`` and ``entropy`` are logged scalars.
    :meth:`lagrangian` gives the plain Lagrangian total; :class:`~hcrl_torchrl.HarmonicGradientOptimizerWrapper`'s
    default keys are this loss's.

    DSAC-T (as in its official code, see docs/objectives.md): Gaussian return critics with mean
    ``state_action_value`` and std ``state_action_value_std``; a target policy (``delay_actor``); the target
    mean uses min over the target critics' means (expected-value substitution), the sampled target return
    ``Z' = Q'_k + clip(z, -3, 3) sigma'_k`` comes from the critic k with the smaller mean; the critic gradient
    is variance-adjusted with the moving average sigma_bar of each critic's batch-mean std (rate ``tau_b``),
    the clip bound ``clip_bound * sigma_bar`` and ``epsilon`` (:func:`dsac_t_critic_surrogate`). The cost
    critic is of the same kind, without the entropy term, with the ensemble reduced by ``cost_reduction``
    (for "max" the sampled return comes from the critic with the larger mean). Targets are one-step TD:
    ``r + gamma (1 - terminated) (...)``; truncated transitions bootstrap.

    TorchRL's ``SACLoss`` conventions carry over: ``make_value_estimator(gamma=...)`` sets the discount of the
    reward and cost targets (``cost_gamma=`` apart; the targets are one-step TD, ``ValueEstimators.TD0``),
    ``SoftUpdate(loss, tau=...)`` moves every target, ``set_keys`` renames every key read,
    ``set_vmap_randomness`` and SACLoss's keywords ``num_qvalue_nets``, ``delay_actor``, ``delay_qvalue``,
    ``alpha_init``, ``min_alpha``, ``max_alpha``, ``fixed_alpha``, ``target_entropy``, ``action_spec``,
    ``loss_function``, ``reduction``, ``deactivate_vmap``, ``use_prioritized_weights``.

    Args:
        actor_network: a ProbabilisticActor (e.g. TanhNormal) writing ``action``.
        qvalue_network: reward critic reading observation and ``action``, writing ``state_action_value``
            (and ``state_action_value_std`` for dsac-t); copied into ``num_qvalue_nets`` independent nets.
        cost_qvalue_network: cost critic, same kind, writing ``state_action_cost_value`` (and
            ``state_action_cost_value_std``); copied into ``num_cost_qvalue_nets`` nets (default: as many as
            the reward critic; SAC-Lag implementations such as OmniSafe's use one).
        multiplier: a :class:`~hcrl_torchrl.LagrangeMultiplier` or :class:`~hcrl_torchrl.PIDLagrangeMultiplier`.
        cost_limit: d >= 0 (paper main tables: 0), in the units of J_c, the mean undiscounted episode cost
            that :meth:`update_multiplier` takes (with K costs: one number, or K).

    **K cost objectives.** A multiplier of shape (K,) (``LagrangeMultiplier(..., shape=(K,))``) makes the loss
    carry K costs: the data's ``("next", "cost")`` is [..., K]; ONE cost critic with K outputs (a mean, and for
    DSAC-T a std, per cost: ``make_sac_models(..., num_costs=K)``), copied into ``num_cost_qvalue_nets`` nets;
    every cost column is the one-cost loss of that cost: its targets, its sampled return (the critic picked per
    column), its DSAC-T surrogate with a ``cost_sigma_bar`` of shape (num_cost_qvalue_nets, K) (one moving average
    per net and per column). ``actor_cost``, ``lagrange`` and ``discounted_cost_estimate`` are (K,),
    ``loss_actor_penalty`` is sum_k lambda_k actor_cost[k] and ``loss_qvalue_cost`` the *sum* of the columns'
    critic losses. K = 1 (a 0-d or (1,) multiplier) takes the one-cost code path unchanged.

    Example:
        >>> from hcrl_torchrl.modules import make_sac_models
        >>> from hcrl_torchrl import LagrangeMultiplier
        >>> actor, critic, cost_critic = make_sac_models(obs_dim=3, action_dim=2, num_cells=(32, 32))
        >>> loss = LagrangianSACLoss(actor, critic, cost_critic, multiplier=LagrangeMultiplier())
        >>> td = TensorDict({"observation": torch.randn(8, 3), "action": torch.rand(8, 2) * 2 - 1,
        ...     "next": {"observation": torch.randn(8, 3), "reward": torch.randn(8, 1),
        ...              "cost": torch.rand(8, 1), "done": torch.zeros(8, 1, dtype=torch.bool),
        ...              "terminated": torch.zeros(8, 1, dtype=torch.bool)}}, [8])
        >>> out = loss(td)
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_actor', 'loss_actor_penalty', 'loss_alpha', 'loss_qvalue', 'loss_qvalue_cost']
    """

    @dataclass
    class _AcceptedKeys:
        """Tensordict keys, renamable with ``set_keys``."""

        action: NestedKey = "action"
        state_action_value: NestedKey = "state_action_value"
        state_action_value_std: NestedKey = "state_action_value_std"
        state_action_cost_value: NestedKey = "state_action_cost_value"
        state_action_cost_value_std: NestedKey = "state_action_cost_value_std"
        reward: NestedKey = "reward"
        cost: NestedKey = "cost"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"
        priority: NestedKey = "td_error"
        priority_weight: NestedKey = "priority_weight"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    reward_objective_keys = ["loss_actor"]
    cost_objective_key = "actor_cost"
    penalty_key = "loss_actor_penalty"
    supports_vector_costs = True

    actor_network: TensorDictModule
    qvalue_network: TensorDictModule
    cost_qvalue_network: TensorDictModule
    actor_network_params: TensorDictParams
    qvalue_network_params: TensorDictParams
    cost_qvalue_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams
    target_qvalue_network_params: TensorDictParams
    target_cost_qvalue_network_params: TensorDictParams

    def __init__(
        self,
        actor_network: TensorDictModule,
        qvalue_network: TensorDictModule,
        cost_qvalue_network: TensorDictModule,
        *,
        multiplier,
        cost_limit: float = 0.0,
        critic: str = "dsac-t",
        num_qvalue_nets: int = 2,
        num_cost_qvalue_nets: int | None = None,
        gamma: float = 0.99,
        cost_gamma: float | None = None,
        alpha_init: float | None = None,
        min_alpha: float | None = None,
        max_alpha: float | None = None,
        fixed_alpha: bool = False,
        target_entropy: float | str = "auto",
        action_spec=None,
        cost_reduction: str = "max",
        delay_actor: bool | None = None,
        delay_qvalue: bool = True,
        tau_b: float = 0.005,
        epsilon: float = 0.1,
        clip_z: float = 3.0,
        clip_bound: float = 3.0,
        loss_function: str = "l2",
        reduction: str | None = None,
        deactivate_vmap: bool | None = None,
        use_prioritized_weights: str | bool = "auto",
        **kwargs,
    ) -> None:
        for name in kwargs:
            if name in _UNSUPPORTED_SAC_KWARGS:
                raise TypeError(f"LagrangianSACLoss does not take SACLoss's {name!r}: {_UNSUPPORTED_SAC_KWARGS[name]}")
        if kwargs:
            raise TypeError(f"LagrangianSACLoss got unexpected keyword arguments {sorted(kwargs)}")
        reduction = "mean" if reduction is None else reduction
        check_choice("critic", critic, _CRITICS)
        check_choice("cost_reduction", cost_reduction, _COST_REDUCTIONS)
        check_number("num_qvalue_nets", num_qvalue_nets, low=1, integer=True, type_error=ValueError)
        num_cost_qvalue_nets = num_qvalue_nets if num_cost_qvalue_nets is None else num_cost_qvalue_nets
        check_number("num_cost_qvalue_nets", num_cost_qvalue_nets, low=1, integer=True, type_error=ValueError)
        cost_gamma = gamma if cost_gamma is None else cost_gamma
        for name, value in (("gamma", gamma), ("cost_gamma", cost_gamma)):
            _check_discount(name, value)
        for name, value in (("tau_b", tau_b), ("epsilon", epsilon), ("clip_z", clip_z), ("clip_bound", clip_bound)):
            check_number(name, value, low=0.0, low_open=True, type_error=ValueError)
        if target_entropy != "auto" and not isinstance(target_entropy, (int, float)):
            raise ValueError(f"target_entropy must be 'auto' or a number, got {target_entropy!r}")
        for name, value in (("min_alpha", min_alpha), ("max_alpha", max_alpha)):
            if value is not None:
                check_number(name, value, low=0.0, low_open=True, type_error=ValueError)
        if min_alpha is not None and max_alpha is not None and min_alpha > max_alpha:
            raise ValueError(f"min_alpha ({min_alpha!r}) must be <= max_alpha ({max_alpha!r})")
        super().__init__()
        self._init_lagrangian(multiplier, cost_limit)
        one_cost_width = 2 if critic == "dsac-t" else 1
        if self.num_costs > 1 and _last_linear_width(cost_qvalue_network) == one_cost_width:
            what = "a mean and a std" if critic == "dsac-t" else "one value"
            raise ValueError(
                f"LagrangianSACLoss needs a scalar multiplier (one cost objective) with a one-cost "
                f"cost_qvalue_network, got shape {tuple(multiplier.value.shape)}: the cost critic's last linear layer "
                f"has {one_cost_width} output(s) ({what} of one cost); for K = {self.num_costs} costs build it with "
                f"K outputs (make_sac_models(..., num_costs={self.num_costs}))")
        self.critic = critic
        self.cost_reduction = cost_reduction
        self.num_qvalue_nets, self.num_cost_qvalue_nets = num_qvalue_nets, num_cost_qvalue_nets
        self.gamma, self.cost_gamma = float(gamma), float(cost_gamma)
        self.tau_b, self.epsilon, self.clip_z, self.clip_bound = tau_b, epsilon, clip_z, clip_bound
        self.loss_function = loss_function
        self.reduction = reduction
        self.use_prioritized_weights = use_prioritized_weights
        self.delay_actor = (critic == "dsac-t") if delay_actor is None else bool(delay_actor)
        self.delay_qvalue = bool(delay_qvalue)
        if deactivate_vmap is not None and not isinstance(deactivate_vmap, bool):
            raise ValueError(f"deactivate_vmap must be True, False or None (auto), got {deactivate_vmap!r}")
        self.deactivate_vmap = deactivate_vmap
        self.value_type = ValueEstimators.TD0

        self.convert_to_functional(actor_network, "actor_network", create_target_params=self.delay_actor)
        policy_params = list(actor_network.parameters())
        self.convert_to_functional(qvalue_network, "qvalue_network", num_qvalue_nets,
                                   create_target_params=self.delay_qvalue, compare_against=policy_params)
        self.convert_to_functional(cost_qvalue_network, "cost_qvalue_network", num_cost_qvalue_nets,
                                   create_target_params=self.delay_qvalue, compare_against=policy_params)
        device = next(iter(self.actor_network_params.values(True, True))).device
        if alpha_init is None:
            alpha_init = math.e if critic == "dsac-t" else 1.0  # DSAC-T starts at log alpha = 1
        log_alpha = torch.tensor(math.log(alpha_init), device=device)
        if fixed_alpha:
            self.register_buffer("log_alpha", log_alpha)
        else:
            self.register_parameter("log_alpha", torch.nn.Parameter(log_alpha))
        for name, value in (("min_log_alpha", min_alpha), ("max_log_alpha", max_alpha)):
            self.register_buffer(name, None if value is None else torch.tensor(math.log(value), device=device))
        self._auto_entropy = target_entropy == "auto"
        if self._auto_entropy and action_spec is not None:  # -dim(A) from the spec, as SACLoss does
            target_entropy, self._auto_entropy = -float(math.prod(action_spec.shape[-1:])), False
        self._target_entropy_set = not self._auto_entropy
        self.register_buffer("target_entropy",
                             torch.tensor(math.nan if self._auto_entropy else float(target_entropy), device=device))
        # moving averages of each critic's batch-mean std (DSAC-T); NaN until the first batch
        self.register_buffer("sigma_bar", torch.full((num_qvalue_nets,), math.nan, device=device))
        # (with K costs, one per net and per cost column: (num_cost_qvalue_nets, K))
        self.register_buffer("cost_sigma_bar", torch.full((num_cost_qvalue_nets,) if self.num_costs == 1 else
                                                          (num_cost_qvalue_nets, self.num_costs), math.nan, device=device))
        self._compiled_qvalue_loss = None  # set by compile_critic_loss
        self._make_vmap()
        # the CPU paths (bench.micro.ensemble): critic ensembles evaluated member by member, and a TanhNormal
        # actor's draw without TorchRL's distribution objects (a tuple: not a registered submodule)
        loops = []

        def build_loops() -> None:
            loops.extend((EnsembleLoop(self.qvalue_network, self.qvalue_network_params),
                          EnsembleLoop(self.cost_qvalue_network, self.cost_qvalue_network_params)))

        if deactivate_vmap:  # asked for: a critic the loop cannot evaluate raises here
            build_loops()
            self.ensemble_fast_path = FastPath("LagrangianSACLoss critic ensembles as a loop", True, "deactivate_vmap=True")
        else:
            self.ensemble_fast_path = decide("LagrangianSACLoss critic ensembles as a loop", build_loops)
        self._loop_q, self._loop_qc = loops if self.ensemble_fast_path else (None, None)
        self._decide_actor_path()

    def _decide_actor_path(self) -> None:
        """Whether the actor's draw runs as :func:`~hcrl_torchrl.modules.tanh_normal_rsample` on its network
        (``actor_fast_path`` says which path and why; decided again when the actor's structure changes)."""
        actor = self.actor_network
        parts = []

        def check():
            reason = tanh_normal_decline_reason(actor)
            if reason is None:
                params = actor.module[0]
                parts.extend((params.module, params.in_keys[0], ParamSlots(actor, self.actor_network_params)))
            return reason

        self.actor_fast_path = decide("LagrangianSACLoss actor draw", check)
        # a plain record, not a registered submodule; the guard re-checks the structure the decision read
        self._fast_actor = _FastActorDraw(*parts) if self.actor_fast_path else None
        self._actor_guard = tanh_normal_guard(actor) if self.actor_fast_path else None

    def _make_vmap(self) -> None:
        """The vmapped critic ensembles (rebuilt by ``set_vmap_randomness``)."""
        self._vmap_q = _vmap_func(self.qvalue_network, (None, 0), randomness=self.vmap_randomness)
        self._vmap_qc = _vmap_func(self.cost_qvalue_network, (None, 0), randomness=self.vmap_randomness)

    def _use_loop(self, params: TensorDictBase) -> bool:
        """Whether the ensemble goes through :class:`EnsembleLoop`: ``deactivate_vmap=True``; with ``None`` (the
        default) on CPU parameters outside ``torch.compile`` unless ``vmap_randomness`` is ``"same"`` (the loop
        gives every member its own draws, vmap's ``"different"``)."""
        if self.deactivate_vmap is not None:
            return self.deactivate_vmap
        if not self.ensemble_fast_path:
            return False  # vmap, TorchRL's path
        if torch.compiler.is_compiling() or self.vmap_randomness == "same":
            return False
        return next(iter(params.values(True, True))).device.type == "cpu"

    def make_value_estimator(self, value_type=None, *, gamma: float | None = None, cost_gamma: float | None = None,
                             **hyperparams) -> LagrangianSACLoss:
        """Set the discount of the reward targets (``gamma``) and of the cost targets (``cost_gamma``, default
        ``gamma``), as ``SACLoss.make_value_estimator(gamma=...)`` does. The targets are one-step TD (the only
        ``value_type`` accepted is ``ValueEstimators.TD0``), computed inside the loss from the target networks."""
        if value_type not in (None, ValueEstimators.TD0):
            raise ValueError(f"LagrangianSACLoss computes one-step TD targets (ValueEstimators.TD0); got value_type="
                             f"{value_type!r}")
        if hyperparams:
            raise TypeError(f"LagrangianSACLoss.make_value_estimator takes gamma and cost_gamma, got {sorted(hyperparams)}")
        if gamma is not None:
            self.gamma = _check_discount("gamma", gamma)
            if cost_gamma is None:
                cost_gamma = gamma
        if cost_gamma is not None:
            self.cost_gamma = _check_discount("cost_gamma", cost_gamma)
        return self

    # --- keys ------------------------------------------------------------------------------------------
    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass  # targets are computed in the loss: nothing to forward

    @property
    def in_keys(self):
        keys = [self.tensor_keys.action, ("next", self.tensor_keys.reward), ("next", self.tensor_keys.cost),
                ("next", self.tensor_keys.done), ("next", self.tensor_keys.terminated),
                *self.actor_network.in_keys, *[("next", k) for k in self.actor_network.in_keys],
                *self.qvalue_network.in_keys, *self.cost_qvalue_network.in_keys]
        return list(dict.fromkeys(keys))

    @property
    def out_keys(self):
        return ["loss_actor", "loss_actor_penalty", "actor_cost", "loss_qvalue", "loss_qvalue_cost", "loss_alpha",
                "alpha", "entropy", "lagrange", "discounted_cost_estimate"]

    # --- pieces ----------------------------------------------------------------------------------------
    @property
    def _alpha(self) -> Tensor:
        log_alpha = self.log_alpha.detach()
        if self.min_log_alpha is not None or self.max_log_alpha is not None:
            log_alpha = log_alpha.clamp(self.min_log_alpha, self.max_log_alpha)
        return log_alpha.exp()

    def _sample(self, tensordict: TensorDictBase, params) -> tuple[Tensor, Tensor]:
        """Reparametrised action and its log-probability under the actor with ``params``: for a TanhNormal actor
        the shortcut recognises (:func:`~hcrl_torchrl.modules.tanh_normal_decline_reason`; ``actor_fast_path``
        says which) outside ``torch.compile``, its network under ``params`` and
        :func:`~hcrl_torchrl.modules.tanh_normal_rsample` (TanhNormal's ``rsample_and_log_prob`` arithmetic);
        else the actor's own distribution's ``rsample_and_log_prob``."""
        if self._actor_guard is not None and not torch.compiler.is_compiling() and self._actor_guard.changed():
            self._decide_actor_path()
        if self._fast_actor is not None and not torch.compiler.is_compiling():
            draw = self._fast_actor
            with draw.slots.bound(draw.slots.tensors(params)):
                loc, scale = draw.network(tensordict.get(draw.observation_key))
            action, log_prob = tanh_normal_rsample(loc, scale)
        else:
            action, log_prob = self._sample_from_dist(tensordict, params)
        if self._auto_entropy and not self._target_entropy_set:  # a Python flag: no device read per call
            self.target_entropy.fill_(-float(action.shape[-1]))  # -dim(A)
            self._target_entropy_set = True
        return action, log_prob

    def _sample_from_dist(self, tensordict: TensorDictBase, params) -> tuple[Tensor, Tensor]:
        with set_exploration_type(ExplorationType.RANDOM), params.to_module(self.actor_network,
                                                                             preserve_module_state=False):
            # a shallow selection: the actor's loc/scale (which carry grad) are not written into the input
            dist = self.actor_network.get_dist(tensordict.select(*self.actor_network.in_keys, strict=False))
            if callable(getattr(type(dist), "rsample_and_log_prob", None)):  # the draw's own log-probability
                action, log_prob = dist.rsample_and_log_prob()  # (TanhNormal: from the pre-tanh value)
            else:
                action = dist.rsample()
                log_prob = dist.log_prob(action)
        return action, log_prob

    def _critic_outputs(self, objective: str, params, tensordict: TensorDictBase, action: Tensor):
        """(mean, std or None) of the ``"reward"`` or ``"cost"`` critic ensemble with ``params``, each
        [num_qvalue_nets or num_cost_qvalue_nets, *batch] (the cost critic's with K costs:
        [num_cost_qvalue_nets, *batch, K]), for ``action`` at the states of ``tensordict``."""
        keys = self.tensor_keys
        loop = self._use_loop(params)
        if objective == "reward":
            vmap_fn, network = (self._loop_q if loop else self._vmap_q), self.qvalue_network
            mean_key, std_key = keys.state_action_value, keys.state_action_value_std
        else:
            vmap_fn, network = (self._loop_qc if loop else self._vmap_qc), self.cost_qvalue_network
            mean_key, std_key = keys.state_action_cost_value, keys.state_action_cost_value_std
        td = tensordict.select(*network.in_keys, strict=False)
        td.set(keys.action, action)
        out = vmap_fn(td, params)
        name = "qvalue_network" if objective == "reward" else "cost_qvalue_network"
        if objective == "cost" and self.num_costs > 1:  # K columns, one per cost: kept
            mean = self._cost_columns(_critic_output(out, mean_key, name), mean_key)
            std = (self._cost_columns(_critic_output(out, std_key, name, std_of=mean_key), std_key)
                   if self.critic == "dsac-t" else None)
            return mean, std
        mean = _critic_output(out, mean_key, name).squeeze(-1)
        std = _critic_output(out, std_key, name, std_of=mean_key).squeeze(-1) if self.critic == "dsac-t" else None
        return mean, std

    def _cost_columns(self, value: Tensor, key) -> Tensor:
        """``value`` [..., K] of the cost critic with K costs, or a ValueError naming its shape."""
        if value.shape[-1] != self.num_costs:
            raise ValueError(f"cost_qvalue_network wrote {key!r} of shape {tuple(value.shape)} (ensemble first): "
                             f"{self.num_costs} columns expected, one per cost of the multiplier of shape "
                             f"({self.num_costs},) (make_sac_models(..., num_costs={self.num_costs}))")
        return value

    def _reduce_columns(self, per_sample: Tensor, tensordict: TensorDictBase, weights: Tensor | None) -> Tensor:
        """The K costs' per-sample entries [*batch, K], each column reduced over the samples as ``_reduce_loss``
        reduces the one-cost entry [*batch]: (K,)."""
        return torch.stack([self._reduce_loss(per_sample[..., k], tensordict, weights=weights)
                            for k in range(self.num_costs)])

    @property
    @_cache_values
    def _detached_qvalue_params(self):
        """Frozen views of the reward critics for the actor loss (cached as TorchRL's SACLoss does: the views
        share storage, so they follow the critics' in-place updates)."""
        return self.qvalue_network_params.detach()

    @property
    @_cache_values
    def _detached_cost_qvalue_params(self):
        return self.cost_qvalue_network_params.detach()

    def _reduce_cost(self, values: Tensor) -> Tensor:
        return values.max(0).values if self.cost_reduction == "max" else values.mean(0)

    def actor_loss(self, tensordict: TensorDictBase) -> tuple[Tensor, Tensor, dict]:
        """``loss_actor`` (reward objective, with entropy) and ``actor_cost`` (unscaled cost objective)."""
        weights = self._maybe_get_priority_weight(tensordict)
        action, log_prob = self._sample(tensordict, self.actor_network_params)
        q, _ = self._critic_outputs("reward", self._detached_qvalue_params, tensordict, action)
        qc, _ = self._critic_outputs("cost", self._detached_cost_qvalue_params, tensordict, action)
        loss_actor = self._reduce_loss(self._alpha * log_prob - q.min(0).values, tensordict, weights=weights)
        if self.num_costs == 1:
            loss_cost = self._reduce_loss(self._reduce_cost(qc), tensordict, weights=weights)
        else:  # (K,): each column as the one-cost loss of that cost
            loss_cost = self._reduce_columns(self._reduce_cost(qc), tensordict, weights)
        return loss_actor, loss_cost, {"log_prob": log_prob.detach()}

    def alpha_loss(self, log_prob: Tensor) -> Tensor:
        return self._reduce_loss(-self.log_alpha * (log_prob + self.target_entropy))

    def _targets(self, next_td: TensorDictBase, reward: Tensor, cost: Tensor, not_terminal: Tensor):
        """TD targets (no grad): reward (y_q, y_z) and cost (y_q, y_z); y_z is None for critic="sac". With K
        costs, ``cost`` and the cost targets are [*batch, K], each column that cost's one-cost target."""
        actor_params = self.target_actor_network_params if self.delay_actor else self.actor_network_params
        next_action, next_log_prob = self._sample(next_td, actor_params)
        q_params, qc_params = ((self.target_qvalue_network_params, self.target_cost_qvalue_network_params)
                               if self.delay_qvalue else (self.qvalue_network_params, self.cost_qvalue_network_params))
        q, std = self._critic_outputs("reward", q_params, next_td, next_action)
        qc, stdc = self._critic_outputs("cost", qc_params, next_td, next_action)
        entropy_term = self._alpha * next_log_prob
        cost_not_terminal = not_terminal if self.num_costs == 1 else not_terminal.unsqueeze(-1)
        if self.critic == "sac":
            y_q = reward + self.gamma * not_terminal * (q.min(0).values - entropy_term)
            y_c = cost + self.cost_gamma * cost_not_terminal * self._reduce_cost(qc)
            return (y_q, None), (y_c, None)

        def sampled_return(mean, sd, pick):  # (with K columns: the critic picked per column)
            z = torch.randn_like(mean).clamp(-self.clip_z, self.clip_z)
            returns = mean + z * sd
            if pick == "mean":
                return returns.mean(0)
            index = (mean.argmin(0) if pick == "min" else mean.argmax(0)).unsqueeze(0)
            return returns.gather(0, index).squeeze(0)

        z_r = sampled_return(q, std, "min")
        z_c = sampled_return(qc, stdc, self.cost_reduction)
        y_q = reward + self.gamma * not_terminal * (q.min(0).values - entropy_term)
        y_z = reward + self.gamma * not_terminal * (z_r - entropy_term)
        yc_q = cost + self.cost_gamma * cost_not_terminal * self._reduce_cost(qc)
        yc_z = cost + self.cost_gamma * cost_not_terminal * z_c
        return (y_q, y_z), (yc_q, yc_z)

    @torch.no_grad()
    def _update_sigma_bar(self, buffer: Tensor, std: Tensor) -> Tensor:
        """DSAC-T's moving average of each critic's batch-mean std, moved only in training mode: a forward of
        a loss in ``eval()`` mode (logging, evaluation) reads it and leaves it as it was. With K costs (a buffer
        (nets, K), ``std`` [nets, *batch, K]): one average per critic and per cost column."""
        if buffer.ndim == 2:
            batch_mean = std.detach().reshape(std.shape[0], -1, std.shape[-1]).mean(1)
        else:
            batch_mean = std.detach().reshape(std.shape[0], -1).mean(-1)
        if not self.training:
            return torch.where(torch.isnan(buffer), batch_mean, buffer)
        buffer.copy_(torch.where(torch.isnan(buffer), batch_mean, (1 - self.tau_b) * buffer + self.tau_b * batch_mean))
        return buffer

    def _critic_loss(self, mean: Tensor, std: Tensor | None, y: tuple, sigma_bar: Tensor) -> Tensor:
        """Per-sample loss summed over the ensemble ([*batch], or [*batch, K] for K cost columns)."""
        y_q, y_z = y
        if self.critic == "sac":
            return distance_loss(mean, y_q.expand_as(mean), loss_function=self.loss_function).sum(0)
        if sigma_bar.ndim == 2:  # K cost columns: sigma_bar (nets, K) against mean [nets, *batch, K]
            sb = self._update_sigma_bar(sigma_bar, std).reshape(sigma_bar.shape[0], *([1] * (mean.ndim - 2)),
                                                                 sigma_bar.shape[1])
            return dsac_t_critic_surrogate(mean, std, y_q, y_z, sb, epsilon=self.epsilon,
                                           clip_bound=self.clip_bound).sum(0)
        sb = self._update_sigma_bar(sigma_bar, std).reshape(-1, *([1] * (mean.ndim - 1)))
        return dsac_t_critic_surrogate(mean, std, y_q, y_z, sb, epsilon=self.epsilon,
                                       clip_bound=self.clip_bound).sum(0)

    def compile_critic_loss(self, **compile_kwargs) -> LagrangianSACLoss:
        """Run :meth:`qvalue_loss` (the critics' losses of every iteration, ``forward``'s included) as a
        ``torch.compile``d graph from now on; the actor's losses stay eager (a harmonic step differentiates them
        twice, which a compiled backward would redo in full). The compiled function is the *unbound* method, so
        a copy of the loss (``copy.deepcopy``) computes with its own networks. Returns ``self``."""
        self._compiled_qvalue_loss = torch.compile(type(self).qvalue_loss, **compile_kwargs)
        return self

    def qvalue_loss(self, tensordict: TensorDictBase) -> tuple[Tensor, Tensor, dict]:
        """``loss_qvalue`` and ``loss_qvalue_cost`` (DSAC-T surrogates or twin-Q TD losses; with K costs,
        ``loss_qvalue_cost`` is the sum over the K columns of each column's one-cost loss)."""
        compiled = self._compiled_qvalue_loss
        if compiled is not None and not torch.compiler.is_compiling():
            return compiled(self, tensordict)
        weights = self._maybe_get_priority_weight(tensordict)
        keys = self.tensor_keys
        nxt = tensordict.get("next")
        reward = _required(nxt, keys.reward, "reward").squeeze(-1)
        cost = _required(nxt, keys.cost, "cost")
        if self.num_costs == 1:
            cost = cost.squeeze(-1).to(reward.dtype)
        else:
            if cost.shape[-1] != self.num_costs or cost.shape[:-1] != reward.shape:
                raise ValueError(
                    f"('next', {keys.cost!r}) has shape {tuple(cost.shape)}: {cost.shape[-1]} cost column(s), but the "
                    f"multiplier has shape ({self.num_costs},): [*batch, {self.num_costs}] expected (batch "
                    f"{tuple(reward.shape)}), one column per cost objective")
            cost = cost.to(reward.dtype)
        not_terminal = (~_required(nxt, keys.terminated, "terminated").squeeze(-1)).to(reward.dtype)
        with torch.no_grad():
            y_r, y_c = self._targets(nxt.copy(), reward, cost, not_terminal)
        action = tensordict.get(keys.action)
        q, std = self._critic_outputs("reward", self.qvalue_network_params, tensordict, action)
        qc, stdc = self._critic_outputs("cost", self.cost_qvalue_network_params, tensordict, action)
        loss_q = self._reduce_loss(self._critic_loss(q, std, y_r, self.sigma_bar), tensordict, weights=weights)
        if self.num_costs == 1:
            loss_qc = self._reduce_loss(self._critic_loss(qc, stdc, y_c, self.cost_sigma_bar), tensordict,
                                        weights=weights)
        else:  # each column's one-cost loss, summed: every column's head trained as its own loss would train it
            loss_qc = self._reduce_columns(self._critic_loss(qc, stdc, y_c, self.cost_sigma_bar), tensordict,
                                           weights).sum()
        td_error = (q.detach() - y_r[0].unsqueeze(0)).abs().max(0).values
        return loss_q, loss_qc, {"td_error": td_error}

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._watch_parameters()
        loss_q, loss_qc, meta_q = self.qvalue_loss(tensordict)
        loss_actor, loss_cost, meta_a = self.actor_loss(tensordict)
        loss_alpha = self.alpha_loss(meta_a["log_prob"])
        lagrange = self._lagrange(loss_actor)
        tensordict.set(self.tensor_keys.priority, meta_q["td_error"])
        out = TensorDict(
            {
                "loss_actor": loss_actor,
                # with K costs: sum_k lambda_k actor_cost[k]
                "loss_actor_penalty": lagrange * loss_cost if self.num_costs == 1 else (lagrange * loss_cost).sum(),
                "actor_cost": loss_cost,
                "loss_qvalue": loss_q,
                "loss_qvalue_cost": loss_qc,
                "loss_alpha": loss_alpha,
                "alpha": self._alpha,
                "entropy": -meta_a["log_prob"].mean(),
                "lagrange": lagrange,
                "discounted_cost_estimate": loss_cost.detach(),
            },
            batch_size=[],
        )
        self._clear_weakrefs(tensordict, out, "actor_network_params", "qvalue_network_params",
                             "cost_qvalue_network_params", "target_actor_network_params",
                             "target_qvalue_network_params", "target_cost_qvalue_network_params")
        return out
