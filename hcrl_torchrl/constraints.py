"""Constraint methods as registered specs: one :class:`ConstraintSpec` per method, in one place.

A spec says what a method is: its config name and display label, its multiplier (a factory from the
``constraint/`` config), how the actor combines the reward and cost objectives (the Lagrangian rule, the
harmonic step or CPO's trust-region step), whether it penalises the reward (RCPO), which algorithms it
applies to, and the schema of its ``conf/constraint/<name>.yaml``. The agents, the config check, the report
and the planar benchmark read the spec; nothing else tests a method's name.

Adding a method is one :func:`register_constraint` call plus its config file (docs/architecture.md).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

from torch import Tensor

from .multipliers import ConstantMultiplier, IPOBarrier, LagrangeMultiplier, Multiplier, PIDLagrangeMultiplier
from .validation import check_bool, check_choice, check_number

__all__ = ["CONSTRAINTS", "ConstraintSpec", "constraint_spec", "register_constraint"]

Check = Callable[[str, Any], Any]  # (key, value) -> value, raising ValueError naming the key


@dataclass(frozen=True)
class ConstraintSpec:
    """One constraint-handling method.

    Attributes:
        name: the config name (``constraint=<name>``).
        label: the suffix of the algorithm's display name (``"-HLag"``: DSAC-HLag, PPO-HLag), or the whole
            name for a method known by its own (``"CPO"``).
        make_multiplier: ``(params, shape) -> Multiplier`` from the method's config values.
        combine: ``(reward, cost, lam) -> total`` for methods whose actor follows a weighted sum of the two
            objectives (losses or, equally, their gradients); ``None`` for the harmonic and CPO steps.
        harmonic: the actor steps along the harmonic gradient (HarmonicGradientOptimizerWrapper).
        trust_region: the actor is moved by CPO's trust-region step (critics by minibatches as in PPO).
        penalized_reward: the reward critic and advantage see r - lambda c (RCPO).
        algorithms: where it applies: ``"dsac"``, ``"ppo"``, ``"planar"``.
        schema: the keys of its config besides ``name``, each with its check.
        lr_schedule: the multiplier's step size decays from ``lr`` to ``lr_end`` over the run.
    """

    name: str
    label: str
    make_multiplier: Callable[[Mapping, tuple], Multiplier]
    combine: Callable[[Tensor, Tensor, Tensor], Tensor] | None
    harmonic: bool = False
    trust_region: bool = False
    penalized_reward: bool = False
    algorithms: tuple[str, ...] = ("dsac", "ppo")
    schema: Mapping[str, Check] = field(default_factory=dict)
    lr_schedule: bool = False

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


CONSTRAINTS: dict[str, ConstraintSpec] = {}


def register_constraint(spec: ConstraintSpec) -> ConstraintSpec:
    if spec.name in CONSTRAINTS:
        raise ValueError(f"constraint {spec.name!r} is already registered")
    CONSTRAINTS[spec.name] = spec
    return spec


def constraint_spec(name: str) -> ConstraintSpec:
    """The registered spec of ``name``; a ValueError listing the registered names otherwise."""
    try:
        return CONSTRAINTS[name]
    except (KeyError, TypeError):
        raise ValueError(f"constraint must be one of {tuple(CONSTRAINTS)}, got {name!r}") from None


# --- the schema checks -------------------------------------------------------------------------------------
def _number(**bounds) -> Check:
    return functools.partial(check_number, **bounds, type_error=ValueError)


def _choice(*choices) -> Check:
    return lambda key, value: check_choice(key, value, choices)


_flag: Check = functools.partial(check_bool, type_error=ValueError)
_DUAL_ASCENT = {"lambda0": _number(low=0.0), "lr": _number(low=0.0, low_open=True), "lr_end": _number(low=0.0),
                "activation": _choice("softplus", "projection"), "max_value": _number(low=0.0, low_open=True,
                                                                                     allow_inf=True)}


# --- the multipliers ---------------------------------------------------------------------------------------
def _lagrange(p: Mapping, shape=()) -> Multiplier:
    return LagrangeMultiplier(p["lambda0"], lr=p["lr"], activation=p["activation"], max_value=p["max_value"],
                              shape=shape)


def _pid(p: Mapping, shape=()) -> Multiplier:
    return PIDLagrangeMultiplier(p["lambda0"], kp=p["kp"], ki=p["ki"], kd=p["kd"], max_value=p["max_value"], shape=shape)


def _ipo(p: Mapping, shape=()) -> Multiplier:
    return IPOBarrier(kappa=p["kappa"], max_weight=p["max_value"])


def _zero(p: Mapping, shape=()) -> Multiplier:
    return ConstantMultiplier(0.0)


# --- the actor rules ---------------------------------------------------------------------------------------
def _reward_only(reward, cost, lam):
    return reward


def _lagrangian(reward, cost, lam):
    return reward + lam * cost


def _normalized_lagrangian(reward, cost, lam):  # IPO / OmniSafe: the barrier's weight, normalised
    return (reward + lam * cost) / (1.0 + lam)


register_constraint(ConstraintSpec("none", "", _zero, _reward_only, schema={}))
register_constraint(ConstraintSpec("lag", "-Lag", _lagrange, _lagrangian, algorithms=("dsac", "ppo", "planar"),
                                   schema=_DUAL_ASCENT, lr_schedule=True))
register_constraint(ConstraintSpec(
    "pid", "-PIDLag", _pid, _lagrangian, algorithms=("dsac", "ppo", "planar"),
    schema={"lambda0": _number(low=0.0), "kp": _number(low=0.0), "ki": _number(low=0.0), "kd": _number(low=0.0),
            "max_value": _number(low=0.0, low_open=True, allow_inf=True)}))
register_constraint(ConstraintSpec("hlag", "-HLag", _lagrange, None, harmonic=True,
                                   algorithms=("dsac", "ppo", "planar"),
                                   schema={**_DUAL_ASCENT, "adaptive_rho": _flag}, lr_schedule=True))
register_constraint(ConstraintSpec("rcpo", "RCPO", _lagrange, _reward_only, penalized_reward=True,
                                   algorithms=("ppo",), schema=_DUAL_ASCENT, lr_schedule=True))
register_constraint(ConstraintSpec(
    "ipo", "IPO", _ipo, _normalized_lagrangian, algorithms=("ppo",),
    schema={"kappa": _number(low=0.0, low_open=True), "max_value": _number(low=0.0, low_open=True)}))
register_constraint(ConstraintSpec(
    "cpo", "CPO", _zero, None, trust_region=True, algorithms=("ppo",),
    schema={"target_kl": _number(low=0.0, low_open=True), "cg_iterations": _number(low=1, integer=True),
            "cg_damping": _number(low=0.0)}))
