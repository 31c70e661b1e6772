"""Network builders for the paper's agents (Table 8: 3 x 256 GELU MLPs), as standard TorchRL modules.

``make_sac_models`` returns a tanh-Gaussian ProbabilisticActor and reward / cost critics that read
``observation`` and ``action``; with ``distributional=True`` the critics are DSAC-T Gaussian return critics
writing a mean and a std (softplus). ``make_ppo_models`` returns a tanh-Gaussian actor and reward / cost
state-value critics. Any TorchRL modules with the same keys work with the losses just as well.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import torch
from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModule, TensorDictModuleBase
from torch import nn
from torchrl.envs.utils import ExplorationType, exploration_type
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.modules.distributions.continuous import SafeTanhTransform
from torchrl.modules.distributions.utils import safetanh_noeps

from .fastpath import FastPath, ModuleTreeGuard, UpstreamPin, class_functions, decide
from .validation import check_choice

__all__ = ["ACTIVATIONS", "TANH_NORMAL_PIN", "GaussianParams", "TanhNormalSampler", "make_ppo_models",
           "make_sac_models", "prebound_forward", "tanh_normal_decline_reason", "tanh_normal_guard", "tanh_normal_parts",
           "tanh_normal_rsample"]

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
                    obs_key="observation", num_costs: int = 1):
    """(actor, reward critic, cost critic) for :class:`~hcrl_torchrl.objectives.LagrangianSACLoss`; the cost
    critic has ``num_costs`` outputs (one value per cost; distributional: one mean and one std per cost, the
    last layer's first ``num_costs`` units the means, the next ``num_costs`` the stds)."""

    def critic(prefix: str, outputs: int = 1):
        keys = [f"state_action_{prefix}value"] + ([f"state_action_{prefix}value_std"] if distributional else [])
        net = _mlp(obs_dim + action_dim, 2 * outputs if distributional else outputs, num_cells, activation)
        if distributional:
            net = _MLPHead(net, GaussianParams("softplus"))
        return ValueOperator(net, in_keys=[obs_key, "action"], out_keys=keys)

    return (_actor(obs_dim, action_dim, num_cells, activation, low, high, obs_key), critic(""),
            critic("cost_", num_costs))


def make_ppo_models(obs_dim: int, action_dim: int, *, num_cells: Sequence[int] = (256, 256, 256),
                    activation=nn.GELU, low: float = -1.0, high: float = 1.0, obs_key="observation", num_costs: int = 1):
    """(actor, reward value critic, cost value critic) for :class:`~hcrl_torchrl.objectives.LagrangianPPOLoss`; the
    cost critic has ``num_costs`` outputs (one value per cost)."""

    def critic(out_key: str, outputs: int = 1):
        return ValueOperator(_mlp(obs_dim, outputs, num_cells, activation), in_keys=[obs_key], out_keys=[out_key])

    return (_actor(obs_dim, action_dim, num_cells, activation, low, high, obs_key),
            critic("state_value"), critic("state_cost_value", num_costs))


_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))
_LOG_2 = math.log(2.0)


def tanh_normal_rsample(loc: torch.Tensor, scale: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(action, log-probability) of one reparametrised draw of TorchRL's ``TanhNormal(loc, scale)`` on [-1, 1]:
    the arithmetic of its ``rsample_and_log_prob`` (the log-probability from the pre-tanh draw, with
    TorchRL's safe tanh), differentiable in ``loc`` and ``scale``."""
    # method calls, not Python operators: Tensor's reflected and power operators go through a Python wrapper
    # each, which at batch 1 costs as much as the arithmetic (same kernels, same bits)
    noise = torch.empty(loc.shape, dtype=loc.dtype, device=loc.device).normal_()  # contiguous, as TorchRL's
    preimage = noise.mul(scale).add(loc)  # loc + noise * scale
    lim = 1.0 - torch.finfo(preimage.dtype).resolution
    action = preimage.tanh().clamp(-lim, lim)  # TorchRL's safe tanh
    log_normal = (preimage - loc).pow(2).neg().div(scale.pow(2).mul(2)).sub(scale.log()).sub(_LOG_SQRT_2PI)
    log_det = torch.rsub(preimage, _LOG_2).sub(nn.functional.softplus(preimage.mul(-2.0))).mul(2.0)
    return action, log_normal.sum(-1).sub(log_det.sum(-1))


#: TorchRL's TanhNormal draw, whose arithmetic :func:`tanh_normal_rsample` repeats
TANH_NORMAL_PIN = UpstreamPin(
    "TorchRL's TanhNormal draw (TanhNormal, SafeTanhTransform, safetanh_noeps)",
    lambda: [*class_functions(TanhNormal), *class_functions(SafeTanhTransform), safetanh_noeps],
    {"7f1bd9a2fa579966"}, "torchrl 0.15.0")

# the TanhNormal keyword arguments the draw reads, with the values tanh_normal_rsample computes for
_TANH_NORMAL_KWARGS = {"low": -1.0, "high": 1.0, "tanh_loc": False, "safe_tanh": True, "event_dims": 1,
                       "upscale": None}  # upscale only acts with tanh_loc


def _equals_everywhere(value, target: float) -> bool:
    return bool(torch.as_tensor(value).eq(target).all())


def tanh_normal_decline_reason(actor, *, collecting: bool = False) -> str | None:
    """Why :func:`tanh_normal_rsample` cannot stand for ``actor``'s draw, or None when it can: a
    ProbabilisticActor (or the ProbabilisticTensorDictSequential of TorchRL's ``tanh_normal`` model config) of one TensorDictModule reading one key and writing (loc, scale), then a TanhNormal on
    [-1, 1] (number or tensor bounds) with TorchRL's safe tanh and no ``tanh_loc``, one sample, no generator, no
    spec projection; with ``collecting`` (the exploration forward) also ``return_log_prob=True``. Call it
    through :func:`~hcrl_torchrl.fastpath.decide`, which turns an exception into a decline."""
    mismatch = TANH_NORMAL_PIN.mismatch()
    if mismatch:
        return mismatch
    if type(actor) not in (ProbabilisticActor, ProbabilisticTensorDictSequential):  # a subclass may compute otherwise
        return f"the actor is a {type(actor).__name__}, not a ProbabilisticActor or ProbabilisticTensorDictSequential"
    modules = actor.module
    if not isinstance(modules, nn.ModuleList) or len(modules) != 2:
        return "the actor is not one network module followed by its distribution module"
    params, probabilistic = modules
    if type(params) is not TensorDictModule or len(params.in_keys) != 1 or len(params.out_keys) != 2:
        return f"the network module is a {type(params).__name__} of keys {params.in_keys} -> {params.out_keys}, " \
               "not a TensorDictModule of one key -> (loc, scale)"
    if probabilistic.distribution_class is not TanhNormal:
        return f"the distribution is {getattr(probabilistic.distribution_class, '__name__', probabilistic.distribution_class)}, not TanhNormal"
    kwargs = dict(probabilistic.distribution_kwargs or {})
    unknown = sorted(set(kwargs) - set(_TANH_NORMAL_KWARGS))
    if unknown:
        return f"TanhNormal keyword arguments {unknown} are not ones the shortcut knows"
    if not (_equals_everywhere(kwargs.get("low", -1.0), -1.0) and _equals_everywhere(kwargs.get("high", 1.0), 1.0)):
        return "the action bounds are not [-1, 1] (TanhNormal then rescales its draw)"
    for name in ("tanh_loc", "safe_tanh"):
        if name in kwargs and kwargs[name] is not _TANH_NORMAL_KWARGS[name]:
            return f"TanhNormal {name}={kwargs[name]!r}"
    if kwargs.get("event_dims") not in (None, 1):
        return f"TanhNormal event_dims={kwargs['event_dims']!r}"
    if dict(zip(probabilistic.dist_keys, probabilistic.in_keys)) != dict(zip(("loc", "scale"), params.out_keys)):
        return f"the distribution reads {probabilistic.in_keys}, not the network's (loc, scale) {params.out_keys}"
    if getattr(probabilistic, "num_samples", None) is not None or getattr(probabilistic, "generator", None) is not None:
        return "the distribution module draws several samples or from its own generator"
    if getattr(actor, "_spec", None) is not None and getattr(actor, "safe", False):
        return "the actor projects its action on its spec (safe=True)"
    if collecting and not probabilistic.return_log_prob:
        return "the actor does not write its log-probability (return_log_prob=False)"
    return None


def tanh_normal_parts(actor) -> tuple[nn.Module, str] | None:
    """(network, observation key) of an actor whose draw :func:`tanh_normal_rsample` computes
    (:func:`tanh_normal_decline_reason`), or None for any other actor (its own distribution must be used);
    never raises."""
    if not decide("tanh_normal_parts", lambda: tanh_normal_decline_reason(actor)):
        return None
    params = actor.module[0]
    return params.module, params.in_keys[0]


def tanh_normal_guard(actor) -> ModuleTreeGuard:
    """What a TanhNormal shortcut inspected of ``actor`` and a user could change afterwards."""
    probabilistic = actor.module[1]
    return ModuleTreeGuard(actor, attributes=[(probabilistic, "distribution_class"),
                                              (probabilistic, "distribution_kwargs"),
                                              (probabilistic, "return_log_prob")],
                           mappings=[probabilistic.distribution_kwargs or {}])


#: activation module types the pre-bound forward calls as plain functions
_ACTIVATION_FUNCTIONS = {nn.Tanh: lambda m: torch.tanh, nn.ReLU: lambda m: torch.relu,
                         nn.GELU: lambda m: lambda x: nn.functional.gelu(x, approximate=m.approximate)}


def prebound_forward(net: nn.Module) -> tuple[list[Callable], tuple[dict, ...]] | None:
    """``net``'s forward as a list of plain functions applied in turn, for a net made only of (nested)
    ``nn.Sequential`` / one-input TorchRL ``MLP`` containers, ``nn.Linear`` layers, the :data:`ACTIVATIONS` and a
    final :class:`GaussianParams` head; None for any other net. The functions read each layer's parameters at
    every call (a loaded state dict or swapped parameters are seen) and compute what the modules compute,
    without ``nn.Module.__call__``'s per-module dispatch, which at batch 1 costs more than the arithmetic of a
    small MLP. With them come the dicts holding the forward (pre-)hooks of those modules and the global ones:
    registering a hook adds to these same dicts, so while ``any(dicts)`` the modules must be called instead."""
    from torch.nn.modules import module as _module

    steps: list[Callable] = []
    hooks: list[dict] = [_module._global_forward_hooks, _module._global_forward_pre_hooks]
    head_seen = False

    def walk(module: nn.Module) -> bool:
        nonlocal head_seen
        hooks.extend((module._forward_hooks, module._forward_pre_hooks))
        if type(module) is nn.Sequential or (type(module) is MLP and not module._reshape_out):
            return all(walk(child) for child in module)
        if head_seen:
            return False  # the head must come last
        if type(module) is nn.Linear:
            steps.append(lambda x, m=module: nn.functional.linear(x, m.weight, m.bias))
        elif type(module) in _ACTIVATION_FUNCTIONS:
            steps.append(_ACTIVATION_FUNCTIONS[type(module)](module))
        elif type(module) is GaussianParams:
            steps.append(module.forward)
            head_seen = True
        else:
            return False
        return True

    try:
        recognised = walk(net)
    except Exception:  # noqa: BLE001 - a module this walk cannot read is one it does not recognise
        return None
    return (steps, tuple(hooks)) if recognised and steps else None


class TanhNormalSampler(TensorDictModuleBase):
    """The exploration forward of a TanhNormal actor (e.g. from :func:`make_sac_models` or TorchRL's scripts),
    without TorchRL's distribution objects: the same network and parameters, the same random draw and the same
    arithmetic as ``TanhNormal.rsample_and_log_prob`` (bit-for-bit equal ``loc``, ``scale``, ``action`` and
    ``action_log_prob``; tests/test_objectives.py), at a fraction of the per-call cost that dominates
    collection at batch 1. A network of the builders' shape (:func:`prebound_forward`) runs as plain
    functions on its own parameters, unless a forward hook is registered on it. For exploration types other
    than RANDOM, and for actors the shortcut does not recognise (:func:`tanh_normal_decline_reason`), it calls
    the actor itself; ``fast_path`` says which and why. A submodule or distribution setting of the actor
    changed afterwards makes it decide again at the next call. Pass it to the collector; keep the actor for
    the losses.
    """

    def __init__(self, actor: ProbabilisticActor) -> None:
        super().__init__()
        self.actor = actor
        self.in_keys, self.out_keys = list(actor.in_keys), list(actor.out_keys)
        self._decide()

    def _decide(self) -> None:
        actor = self.actor
        self.fast_path: FastPath = decide("TanhNormalSampler", lambda: tanh_normal_decline_reason(actor, collecting=True))
        self._guard = None
        if self.fast_path:
            params, probabilistic = actor.module
            self._guard = tanh_normal_guard(actor)
            self.net, self._obs_key = params.module, params.in_keys[0]
            self._loc_key, self._scale_key = params.out_keys
            self._action_key, self._log_prob_key = probabilistic.out_keys[0], probabilistic.log_prob_key
            self._steps, self._hooks = prebound_forward(self.net) or (None, ())

    def __reduce__(self):
        # pickled as its actor (multiprocess collectors send the policy to their workers): the shortcut's plain
        # functions are rebuilt, and the decision taken again, where it is unpickled
        return type(self), (self.actor,)

    @property
    def fast(self) -> bool:
        return self.fast_path.active

    def _net_forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if self._steps is None or any(self._hooks):
            return self.net(x)
        for step in self._steps:
            x = step(x)
        return x

    def forward(self, tensordict):
        if self._guard is not None and self._guard.changed():
            self._decide()
        if not self.fast_path or exploration_type() != ExplorationType.RANDOM:
            return self.actor(tensordict)
        loc, scale = self._net_forward(tensordict.get(self._obs_key))
        action, log_prob = tanh_normal_rsample(loc, scale)
        tensordict.set(self._loc_key, loc)
        tensordict.set(self._scale_key, scale)
        tensordict.set(self._action_key, action)
        tensordict.set(self._log_prob_key, log_prob)
        return tensordict
