"""Constraint methods as strategy objects: one :class:`ConstraintMethod` per method, registered by name.

A method is an object that knows everything that distinguishes it: its config name and display label, the
algorithms it applies to and the schema of its ``conf/constraint/<name>.yaml``, its multiplier (a factory from
that config) and the multiplier's step-size schedule, and how the actor steps (:meth:`ConstraintMethod.actor_update`
returns an :class:`ActorUpdate` whose ``backward(loss_td)`` adds the actor's gradient to ``.grad``). The
agents, the config check, the campaign, the report and the planar benchmark call the method; none of them
branches on what kind of method it is. The strategies:

* :class:`WeightedSum`: the actor follows a weighted sum of the two objectives (``none``, ``lag``, ``pid``,
  ``ipo``), i.e. its gradient ``rule(g_r, g_c, lambda)``;
* :class:`HarmonicLagrangian`: the actor steps along the harmonic gradient (``hlag``,
  :func:`~hcrl_torchrl.backward.harmonic_backward`);
* :class:`PenalizedReward`: RCPO, the reward critic and advantage see ``r - lambda c`` and the actor follows
  the reward objective alone;
* :class:`TrustRegion`: CPO, whose actor is moved by the trust-region step of its own agent.

Adding a method is one :func:`register_constraint` call plus its config file (docs/architecture.md).
"""

from __future__ import annotations

import functools
import warnings
from typing import Any, Callable, Mapping

import torch
from torch import Tensor

from .harmonic import batched_gram, batched_gram_matrix, harmonic_weights, harmonic_weights_k
from .multipliers import ConstantMultiplier, IPOBarrier, LagrangeMultiplier, Multiplier, PIDLagrangeMultiplier
from .optim import HarmonicGradientOptimizerWrapper
from .schedules import linear
from .validation import check_bool, check_choice, check_number

__all__ = ["CONSTRAINTS", "ActorUpdate", "ConstraintMethod", "ConstraintSpec", "DUAL_ASCENT_SCHEMA",
           "HarmonicLagrangian", "HarmonicUpdate", "PENALIZED_REWARD", "PenalizedReward", "TrustRegion",
           "WeightedSum", "WeightedSumUpdate", "constraint_method", "constraint_spec", "lagrange_multiplier",
           "register_constraint"]

Check = Callable[[str, Any], Any]  # (key, value) -> value, raising ValueError naming the key
Rule = Callable[[Tensor, Tensor, Tensor], Tensor]  # (reward, cost, lambda) -> total
MultiplierFactory = Callable[[Mapping, tuple], Multiplier]  # (the method's config, shape) -> multiplier


# --- how the actor steps -----------------------------------------------------------------------------------
class ActorUpdate:
    """The actor's step of one method. :meth:`backward` adds the actor's gradient to ``.grad`` from the loss
    TensorDict and returns statistics to log; :meth:`objective` is the scalar whose gradient that is, where
    there is one (a compiled update then backpropagates it with the critics' losses in one call), else None."""

    def backward(self, loss_td: Mapping) -> dict[str, Tensor]:
        raise NotImplementedError

    def objective(self, loss_td: Mapping) -> Tensor | None:
        return None

    #: whether the step depends on :meth:`set_constraint_active` (the agents read J_c > d, a host read, only then)
    uses_constraint_state = False

    def set_constraint_active(self, active: bool) -> None:
        """Told once per collected batch whether the constraint is active (J_c > d); most steps ignore it."""


class WeightedSumUpdate(ActorUpdate):
    """The gradient of ``rule(reward, cost, lambda)``: the summed reward losses, the unscaled cost loss and the
    multiplier read from the loss TensorDict."""

    def __init__(self, rule: Rule, reward_keys, cost_key, multiplier_key="lagrange") -> None:
        self.rule, self.reward_keys, self.cost_key, self.multiplier_key = rule, list(reward_keys), cost_key, multiplier_key

    def objective(self, loss_td: Mapping) -> Tensor:
        loss_r = sum(loss_td[k] for k in self.reward_keys)
        return self.rule(loss_r, loss_td[self.cost_key], loss_td[self.multiplier_key])

    def backward(self, loss_td: Mapping) -> dict[str, Tensor]:
        self.objective(loss_td).backward()
        return {}


class HarmonicUpdate(ActorUpdate):
    """The harmonic gradient of the two objectives (:class:`~hcrl_torchrl.HarmonicGradientOptimizerWrapper`
    around the actor's optimizer), logged as ``harmonic/<stat>``. ``normalize``: both objectives divided by
    1 + lambda first; the harmonic gradient is positively homogeneous in (g_r, g_c), so that is h / (1 + lambda),
    the harmonic step of OmniSafe's normalised Lagrangian.

    ``inactive_step``: ``"harmonic"`` (the paper's rule: the harmonic step whatever J_c) or ``"lagrangian"``: while
    the latest J_c is within the limit (J_c <= d, :meth:`set_constraint_active`), the Lagrangian direction
    g_r + lambda g_c instead, logged as ``harmonic/inactive`` = 1 (there is nothing to trade off then, and the
    harmonic step's push of size rho ||g_hat|| along a g_c that carries no signal only costs return).
    """

    def __init__(self, wrapper: HarmonicGradientOptimizerWrapper, normalize: bool = False,
                 inactive_step: str = "harmonic") -> None:
        self.wrapper, self.normalize = wrapper, bool(normalize)
        self.inactive_step = check_choice("inactive_step", inactive_step, INACTIVE_STEPS)
        self.uses_constraint_state = self.inactive_step == "lagrangian"
        self.constraint_active = True

    def set_constraint_active(self, active: bool) -> None:
        self.constraint_active = bool(active)

    def normalizer(self, lam: Tensor) -> Tensor | None:
        """What both objectives are divided by: 1 + sum(lambda) with ``normalize`` (OmniSafe's surrogate), else
        None. (The compiled PPO step reads the rule here too.)"""
        return 1.0 + lam.sum() if self.normalize else None

    def inactive_objective(self, reward: Tensor, cost: Tensor, lam: Tensor) -> Tensor:
        """The Lagrangian objective the ``lagrangian`` inactive step descends: reward + lambda . cost, divided by
        :meth:`normalizer` where the objectives are normalised."""
        objective = reward + _penalty(cost, lam)
        scale = self.normalizer(lam)
        return objective if scale is None else objective / scale

    def backward(self, loss_td: Mapping) -> dict[str, Tensor]:
        if self.inactive_step == "lagrangian":
            if not self.constraint_active:
                reward, cost, lam = self.wrapper.keys.read(loss_td)
                self.inactive_objective(reward, cost, lam).backward()
                return {"harmonic/inactive": torch.ones((), device=lam.device)}
            return {**self._harmonic(loss_td), "harmonic/inactive": torch.zeros(())}
        return self._harmonic(loss_td)

    def _harmonic(self, loss_td: Mapping) -> dict[str, Tensor]:
        if self.normalize:
            keys = self.wrapper.keys
            scale = self.normalizer(loss_td[keys.multiplier])
            reward = keys.reward if isinstance(keys.reward, list) else [keys.reward]
            loss_td = {**{k: loss_td[k] for k in (*reward, keys.cost, keys.multiplier)},
                       **{k: loss_td[k] / scale for k in (*reward, keys.cost)}}
        self.wrapper.backward(loss_td)
        return {f"harmonic/{k}": v for k, v in self.wrapper.last_stats.items() if k != "finite"}


class _NoGradientUpdate(ActorUpdate):
    def __init__(self, method: str) -> None:
        self.method = method

    def backward(self, loss_td: Mapping) -> dict[str, Tensor]:
        raise TypeError(f"constraint={self.method} moves the actor by its own step, not by a gradient of the losses "
                        "(its agent takes that step: CPOAgent)")


# --- the methods -------------------------------------------------------------------------------------------
class ConstraintMethod:
    """One constraint-handling method (a strategy: subclasses say how the actor steps).

    Args:
        name: the config name (``constraint=<name>``).
        label: the suffix of the algorithm's display name (``"-HLag"``: DSAC-HLag, PPO-HLag), or the whole
            name of a method known by its own (``"CPO"``).
        make_multiplier: ``(config, shape) -> Multiplier`` from the method's config values.
        algorithms: where it applies: ``"dsac"``, ``"ppo"``, ``"planar"``.
        schema: the keys of its config besides ``name``, each with its check.
        multiplier_rate: the config keys ``(start, end)`` of the multiplier's step size, decayed linearly over
            the run (the paper's Table 8), or None for a multiplier without one.
    """

    uses_rho0 = False  # the trust-region factor rho0 is one of the method's settings (the harmonic step's)
    reward_key: str | None = None  # the reward the critic and the advantage read, when not the env's

    def __init__(self, name: str, label: str, make_multiplier: MultiplierFactory, *,
                 algorithms: tuple[str, ...] = ("dsac", "ppo"), schema: Mapping[str, Check] | None = None,
                 multiplier_rate: tuple[str, str] | None = None) -> None:
        self.name, self.label, self._make_multiplier = name, label, make_multiplier
        self.algorithms, self.schema = tuple(algorithms), dict(schema or {})
        self.multiplier_rate = multiplier_rate

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r})"

    def display(self, algorithm: str) -> str:
        """``"DSAC-HLag"``, ``"PPO-Lag"``, ``"DSAC"``, ``"CPO"`` ..."""
        if self.label and not self.label.startswith("-"):
            return self.label
        return f"{algorithm.upper()}{self.label}"

    def check(self, params: Mapping, algorithm: str | None = None) -> None:
        """Refuse a config of this method: a missing or bad key, an unknown key, an algorithm it does not fit."""
        if algorithm is not None and algorithm not in self.algorithms:
            fits = " or ".join(self.algorithms)
            raise ValueError(f"constraint={self.name} does not apply to {algorithm} (only to {fits})")
        keys = set(params) - {"name"}
        unknown, missing = sorted(keys - set(self.schema)), sorted(set(self.schema) - keys)
        if unknown or missing:
            raise ValueError(f"constraint={self.name}: " + "; ".join(
                ([f"unknown keys {unknown}"] if unknown else []) + ([f"missing keys {missing}"] if missing else []))
                + f" (it takes {sorted(self.schema)})")
        for key, check in self.schema.items():
            check(f"constraint.{key}", params[key])

    def make_multiplier(self, params: Mapping, shape: tuple = ()) -> Multiplier:
        return self._make_multiplier(params, shape)

    def multiplier_rates(self, params: Mapping) -> tuple[float | None, float | None]:
        """``(start, end)`` of the multiplier's step size from the method's config (``(None, None)``: none)."""
        if self.multiplier_rate is None:
            return None, None
        return tuple(params.get(key) for key in self.multiplier_rate)

    def schedule_multiplier(self, multiplier: Multiplier, rates: tuple, fraction: float) -> None:
        """Set the multiplier's step size at ``fraction`` of the run (linear from ``rates[0]`` to ``rates[1]``)."""
        if self.multiplier_rate is None or rates[0] is None:
            return
        multiplier.lr = linear(rates[0], rates[1], fraction)

    def actor_update(self, optimizer: torch.optim.Optimizer, *, reward_keys, cost_key, rho0: float = 0.9,
                     adaptive_rho: bool = False, normalize: bool = False, inactive_step: str = "harmonic") -> ActorUpdate:
        """The actor's step, over the actor's ``optimizer``, reading the loss TensorDict's ``reward_keys``
        (summed) and ``cost_key``; ``normalize``: the objectives divided by 1 + lambda (OmniSafe's Lagrangian
        surrogate, (A_r - lambda A_c) / (1 + lambda), and its SAC-Lag actor loss); ``inactive_step``: the harmonic
        step's rule while the constraint is satisfied (:class:`HarmonicUpdate`)."""
        raise NotImplementedError

    def penalize(self, data, multiplier_value: Tensor) -> None:
        """Prepare an on-policy batch before its advantages (RCPO writes the penalised reward); nothing here."""

    # --- the 0.1 spec's flags, read-only and deprecated: what the strategy object now says by its kind -----
    def _deprecated(self, name: str, value):
        warnings.warn(f"ConstraintMethod.{name} is deprecated (0.1's spec flags): the method's kind and its "
                      "actor_update say it now", DeprecationWarning, stacklevel=3)
        return value

    @property
    def harmonic(self) -> bool:
        return self._deprecated("harmonic", isinstance(self, HarmonicLagrangian))

    @property
    def trust_region(self) -> bool:
        return self._deprecated("trust_region", isinstance(self, TrustRegion))

    @property
    def penalized_reward(self) -> bool:
        return self._deprecated("penalized_reward", isinstance(self, PenalizedReward))

    @property
    def lr_schedule(self) -> bool:
        return self._deprecated("lr_schedule", self.multiplier_rate is not None)

    @property
    def combine(self):
        return self._deprecated("combine", getattr(self, "rule", None))

    def direction(self, grad_f: Tensor, grad_c: Tensor, lam: Tensor, *, rho0: float, adaptive: bool):
        """The planar benchmark's primal direction from batched gradients ``[N, 2]`` and ``lam`` ``[N]`` (K
        constraints: ``grad_c [N, K, 2]``, ``lam [N, K]``); returns ``(direction, ||h|| / ||g_hat||`` or None)``."""
        raise TypeError(f"constraint={self.name} has no planar direction (it applies to {' and '.join(self.algorithms)})")


class WeightedSum(ConstraintMethod):
    """The actor follows ``rule(reward, cost, lambda)``: ``r + lambda c`` (Lagrangian, PID Lagrangian), ``r``
    (unconstrained), ``(r + lambda c) / (1 + lambda)`` (IPO). On gradients the rule gives the same weights."""

    def __init__(self, name: str, label: str, make_multiplier: MultiplierFactory, rule: Rule, **kwargs) -> None:
        super().__init__(name, label, make_multiplier, **kwargs)
        self.rule = rule

    def actor_update(self, optimizer, *, reward_keys, cost_key, rho0=0.9, adaptive_rho=False,
                     normalize=False, inactive_step="harmonic") -> ActorUpdate:
        return WeightedSumUpdate(_normalized(self.rule) if normalize else self.rule, reward_keys, cost_key)

    def direction(self, grad_f, grad_c, lam, *, rho0, adaptive):
        if grad_c.dim() == grad_f.dim() + 1:  # K constraints: grad_c [N, K, 2], lam [N, K]
            if self.rule is not _lagrangian:
                raise TypeError(f"constraint={self.name} has no planar direction for several constraints")
            return grad_f + (lam.unsqueeze(-1) * grad_c).sum(-2), None
        return self.rule(grad_f, grad_c, lam.unsqueeze(-1)), None


class HarmonicLagrangian(ConstraintMethod):
    """H-Lag: the Lagrangian's multiplier, the actor along the harmonic gradient of (g_r, g_c) in the trust region
    of radius ``rho0 * sin(phi / 2)`` (``adaptive_rho``) or ``rho0`` around ``g_r + lambda g_c``."""

    uses_rho0 = True

    def actor_update(self, optimizer, *, reward_keys, cost_key, rho0=0.9, adaptive_rho=False,
                     normalize=False, inactive_step="harmonic") -> ActorUpdate:
        return HarmonicUpdate(HarmonicGradientOptimizerWrapper(optimizer, reward_key=list(reward_keys),
                                                               cost_key=cost_key, rho0=rho0, adaptive_rho=adaptive_rho),
                              normalize=normalize, inactive_step=inactive_step)

    def direction(self, grad_f, grad_c, lam, *, rho0, adaptive):
        if grad_c.dim() == grad_f.dim() + 1:  # K constraints: grad_c [N, K, 2], lam [N, K]: the exact K-cost step
            grads = torch.cat([grad_f.unsqueeze(-2), grad_c], -2)  # [N, K+1, 2], row 0 the objective
            stats = harmonic_weights_k(batched_gram_matrix(grads), lam, rho0, adaptive=adaptive)
            return (stats.weights.to(grads.dtype).unsqueeze(-1) * grads).sum(-2), stats.norm_ratio
        stats = harmonic_weights(batched_gram(grad_f, grad_c), lam, rho0, adaptive=adaptive)
        return stats.w_r.unsqueeze(-1) * grad_f + stats.w_c.unsqueeze(-1) * grad_c, stats.norm_ratio


PENALIZED_REWARD = "penalized_reward"
INACTIVE_STEPS = ("harmonic", "lagrangian")  # HarmonicUpdate's step while the constraint is satisfied


def penalized_reward(data, lam: Tensor) -> Tensor:
    """RCPO's penalised reward r - lambda c (Tessler et al. 2019), the reward inside its return."""
    nxt = data.get("next")
    return nxt.get("reward") - lam.to(nxt.get("reward")) * nxt.get("cost")


class PenalizedReward(WeightedSum):
    """RCPO: the critic and the advantage see ``r - lambda c`` (written into the batch as ``penalized_reward``),
    and the actor follows that advantage's objective alone."""

    reward_key = PENALIZED_REWARD

    def __init__(self, name: str, label: str, make_multiplier: MultiplierFactory, **kwargs) -> None:
        super().__init__(name, label, make_multiplier, _reward_only, **kwargs)

    def penalize(self, data, multiplier_value: Tensor) -> None:
        data.set(("next", PENALIZED_REWARD), penalized_reward(data, multiplier_value))


class TrustRegion(ConstraintMethod):
    """CPO: the actor is moved by the trust-region step of :class:`~hcrl_torchrl.training.CPOAgent` (the
    critics by minibatches as in PPO); its config holds the step's settings."""

    def actor_update(self, optimizer, *, reward_keys, cost_key, rho0=0.9, adaptive_rho=False,
                     normalize=False, inactive_step="harmonic") -> ActorUpdate:
        return _NoGradientUpdate(self.name)


CONSTRAINTS: dict[str, ConstraintMethod] = {}


def register_constraint(method: ConstraintMethod) -> ConstraintMethod:
    if not isinstance(method, ConstraintMethod):
        raise TypeError(f"register_constraint takes a ConstraintMethod, got {type(method).__name__}")
    if method.name in CONSTRAINTS:
        raise ValueError(f"constraint {method.name!r} is already registered")
    CONSTRAINTS[method.name] = method
    return method


def constraint_method(name) -> ConstraintMethod:
    """The registered method of ``name`` (a method object is returned as it is); a ValueError listing the
    registered names otherwise."""
    if isinstance(name, ConstraintMethod):
        return name
    try:
        return CONSTRAINTS[name]
    except (KeyError, TypeError):
        raise ValueError(f"constraint must be one of {tuple(CONSTRAINTS)}, got {name!r}") from None


def constraint_spec(name) -> ConstraintMethod:
    """Deprecated alias of :func:`constraint_method` (0.1 name)."""
    warnings.warn("constraint_spec is deprecated: use constraint_method (the methods are strategy objects now)",
                  DeprecationWarning, stacklevel=2)
    return constraint_method(name)


def ConstraintSpec(name, label, make_multiplier, combine, harmonic=False, trust_region=False, penalized_reward=False,
                   algorithms=("dsac", "ppo"), schema=None, lr_schedule=False) -> ConstraintMethod:  # noqa: N802
    """Deprecated (0.1): the method of the old flag-based spec, as the strategy object it names."""
    warnings.warn("ConstraintSpec is deprecated: register a ConstraintMethod (WeightedSum, HarmonicLagrangian, "
                  "PenalizedReward, TrustRegion)", DeprecationWarning, stacklevel=2)
    kwargs = dict(algorithms=algorithms, schema=schema, multiplier_rate=("lr", "lr_end") if lr_schedule else None)
    if harmonic:
        return HarmonicLagrangian(name, label, make_multiplier, **kwargs)
    if trust_region:
        return TrustRegion(name, label, make_multiplier, **kwargs)
    if penalized_reward:
        return PenalizedReward(name, label, make_multiplier, **kwargs)
    return WeightedSum(name, label, make_multiplier, combine, **kwargs)


# --- the schema checks -------------------------------------------------------------------------------------
def _number(**bounds) -> Check:
    return functools.partial(check_number, **bounds, type_error=ValueError)


def _choice(*choices) -> Check:
    return lambda key, value: check_choice(key, value, choices)


_flag: Check = functools.partial(check_bool, type_error=ValueError)
DUAL_ASCENT_SCHEMA: dict[str, Check] = {
    "lambda0": _number(low=0.0), "lr": _number(low=0.0, low_open=True), "lr_end": _number(low=0.0),
    "activation": _choice("softplus", "projection"), "optimizer": _choice("sgd", "adam"),
    "max_value": _number(low=0.0, low_open=True, allow_inf=True), "normalize": _flag}
"""The config keys of a multiplier learned by dual ascent (:func:`lagrange_multiplier`), with ``normalize`` (the
actor's objective divided by 1 + lambda)."""
PID_SCHEMA: dict[str, Check] = {
    "lambda0": _number(low=0.0), "kp": _number(low=0.0), "ki": _number(low=0.0), "kd": _number(low=0.0),
    "ema_p": _number(low=0.0, high=1.0), "ema_d": _number(low=0.0, high=1.0), "d_delay": _number(low=1, integer=True),
    "max_value": _number(low=0.0, low_open=True, allow_inf=True), "normalize": _flag}
"""The config keys of the PID multiplier."""
_DUAL_ASCENT = DUAL_ASCENT_SCHEMA  # (0.1 name)


# --- the multipliers ---------------------------------------------------------------------------------------
def lagrange_multiplier(p: Mapping, shape=()) -> Multiplier:
    """The dual-ascent multiplier of a config with :data:`DUAL_ASCENT_SCHEMA`'s keys."""
    return LagrangeMultiplier(p["lambda0"], lr=p["lr"], activation=p["activation"], max_value=p["max_value"],
                              optimizer=p.get("optimizer", "sgd"), shape=shape)


_lagrange = lagrange_multiplier  # (0.1 name)


def _pid(p: Mapping, shape=()) -> Multiplier:
    return PIDLagrangeMultiplier(p["lambda0"], kp=p["kp"], ki=p["ki"], kd=p["kd"], max_value=p["max_value"],
                                 ema_p=p.get("ema_p", 0.0), ema_d=p.get("ema_d", 0.0), d_delay=p.get("d_delay", 1),
                                 shape=shape)


def _ipo(p: Mapping, shape=()) -> Multiplier:
    return IPOBarrier(kappa=p["kappa"], max_weight=p["max_value"])


def _zero(p: Mapping, shape=()) -> Multiplier:
    return ConstantMultiplier(0.0)


# --- the actor rules ---------------------------------------------------------------------------------------
def _reward_only(reward, cost, lam):
    return reward


def _penalty(cost, lam):
    """lambda x cost; summed over the K cost objectives of a loss (``lam`` and ``cost`` both of shape (K,)),
    elementwise otherwise (one cost; the planar benchmark's batched gradients)."""
    return (lam * cost).sum() if lam.dim() == 1 and cost.dim() == 1 and lam.shape == cost.shape else lam * cost


def _lagrangian(reward, cost, lam):
    return reward + _penalty(cost, lam)


def _normalized_lagrangian(reward, cost, lam):  # IPO / OmniSafe: the barrier's weight, normalised
    return (reward + lam * cost) / (1.0 + lam)


def _normalized(rule: Rule) -> Rule:
    """``rule``'s objective divided by 1 + lambda (1 + sum_k lambda_k for K costs: OmniSafe's Lagrangian
    surrogates)."""
    return lambda reward, cost, lam: rule(reward, cost, lam) / (1.0 + lam.sum())


_RATE = ("lr", "lr_end")
register_constraint(WeightedSum("none", "", _zero, _reward_only))
register_constraint(WeightedSum("lag", "-Lag", lagrange_multiplier, _lagrangian, algorithms=("dsac", "ppo", "planar"),
                                schema=DUAL_ASCENT_SCHEMA, multiplier_rate=_RATE))
register_constraint(WeightedSum("pid", "-PIDLag", _pid, _lagrangian, algorithms=("dsac", "ppo", "planar"),
                                schema=PID_SCHEMA))
register_constraint(HarmonicLagrangian("hlag", "-HLag", lagrange_multiplier, algorithms=("dsac", "ppo", "planar"),
                                       schema={**DUAL_ASCENT_SCHEMA, "adaptive_rho": _flag,
                                               "inactive_step": _choice(*INACTIVE_STEPS)}, multiplier_rate=_RATE))
register_constraint(PenalizedReward("rcpo", "RCPO", lagrange_multiplier, algorithms=("ppo",), schema=DUAL_ASCENT_SCHEMA,
                                    multiplier_rate=_RATE))
register_constraint(WeightedSum(
    "ipo", "IPO", _ipo, _normalized_lagrangian, algorithms=("ppo",),
    schema={"kappa": _number(low=0.0, low_open=True), "max_value": _number(low=0.0, low_open=True)}))
register_constraint(TrustRegion(
    "cpo", "CPO", _zero, algorithms=("ppo",),
    schema={"target_kl": _number(low=0.0, low_open=True), "cg_iterations": _number(low=1, integer=True),
            "cg_damping": _number(low=0.0)}))
