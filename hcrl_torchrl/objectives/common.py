"""What the Lagrangian losses share: the multiplier, the cost limit and the plain Lagrangian total."""

from __future__ import annotations

import warnings
import weakref

import torch
from tensordict import TensorDictBase
from torch import Tensor, nn

from .. import stepwatch
from ..multipliers import Multiplier
from ..validation import check_number

__all__ = ["LagrangianMixin", "finished_episode_cost", "finished_episode_costs"]

_WATCH_EVERY = 4  # the unstepped-parameter watch looks at every 4th loss call


def _episode_entries(data: TensorDictBase, episode_cost_key, done_key) -> tuple[Tensor, Tensor]:
    """(running episode cost [*batch, K], done [*batch]) of a batch (K = 1 for one cost); a KeyError naming the
    missing key."""
    for key in (episode_cost_key, done_key):
        if data.get(key, None) is None:
            raise KeyError(f"{key!r} is not in the batch: J_c is read from the running episode cost at the end of "
                           "each episode (add RewardSum(in_keys=['cost'], out_keys=['episode_cost']) to the env)")
    shape = data.batch_size
    return data.get(episode_cost_key).reshape(*shape, -1), data.get(done_key).reshape(shape)


def finished_episode_cost(data: TensorDictBase, episode_cost_key=("next", "episode_cost"),
                          done_key=("next", "done")) -> Tensor | None:
    """J_c of a collected batch: the mean undiscounted cost of the episodes that ended in ``data`` (0-d; with K
    cost components, ``episode_cost`` of shape [..., K], one mean per component, shape (K,)).

    ``episode_cost`` is the running episode total (``make_env`` writes it; elsewhere a
    ``RewardSum(in_keys=["cost"], out_keys=["episode_cost"])`` transform does), read where ``done`` is set.
    Returns ``None`` when no episode ended in ``data`` (skip the multiplier update then: the mean of nothing
    is not a cost).
    """
    cost, done = _episode_entries(data, episode_cost_key, done_key)
    done = done.reshape(-1)
    if not bool(done.any()):
        return None
    if cost.shape[-1] == 1:
        return cost.reshape(-1)[done].mean()
    return cost.reshape(-1, cost.shape[-1])[done].mean(0)


def finished_episode_costs(data: TensorDictBase, episode_cost_key=("next", "episode_cost"),
                           done_key=("next", "done")) -> Tensor:
    """The undiscounted costs of the episodes that ended in ``data``, in the order they ended (the batch's time
    dimension, named ``"time"`` by TorchRL's collectors, else its last, runs first): shape (episodes,), or
    (episodes, K) with K cost components; empty when none ended."""
    cost, done = _episode_entries(data, episode_cost_key, done_key)
    if data.batch_dims > 1:
        names = data.names if data._has_names() else [None] * data.batch_dims
        time_dim = names.index("time") if "time" in names else data.batch_dims - 1
        cost, done = cost.movedim(time_dim, 0), done.movedim(time_dim, 0)
    ended = cost.reshape(-1, cost.shape[-1])[done.reshape(-1)]
    return ended[:, 0] if cost.shape[-1] == 1 else ended


def cost_limits(cost_limit, num_costs: int = 1):
    """The cost limit d of ``num_costs`` constraints: a number >= 0 (one constraint, or the same limit for each of
    K), or a sequence of K numbers >= 0 (a tuple is returned then); a ValueError names a bad value."""
    if isinstance(cost_limit, (int, float)) and not isinstance(cost_limit, bool) or num_costs == 1:
        if not isinstance(cost_limit, (int, float)) and len(cost_limit) == 1:  # [d] for one constraint
            cost_limit = cost_limit[0]
        return check_number("cost_limit", cost_limit, low=0.0)
    limits = tuple(cost_limit)
    if len(limits) != num_costs:
        raise ValueError(f"cost_limit must be one number or {num_costs} (one per cost), got {list(limits)}")
    return tuple(check_number(f"cost_limit[{k}]", d, low=0.0) for k, d in enumerate(limits))


class LagrangianMixin:
    """Multiplier handling for a LossModule with one reward objective and one cost objective.

    Subclasses set ``reward_objective_keys`` (the entries summed into the reward objective, gradient g_r),
    ``cost_objective_key`` (the unscaled cost objective, gradient g_c: no ``loss_`` prefix) and ``penalty_key``
    (the ``loss_*`` entry lambda x cost objective). Every ``loss_*`` entry trains its own parameters only, so
    the plain Lagrangian update is the sum of all ``loss_*`` entries, TorchRL's convention.
    """

    reward_objective_keys: list[str]
    cost_objective_key: str
    penalty_key: str
    #: looks (one per _WATCH_EVERY loss calls) in a row at which a parameter had received a new gradient and
    #: had not been stepped, before it is reported
    unstepped_after = 4

    def __getstate__(self):
        return {k: v for k, v in super().__getstate__().items() if k != "_param_watch"}  # (weak references)

    @torch.compiler.disable
    def _watch_parameters(self) -> None:
        """Warn once about parameters that keep receiving gradients from this loss but never change: no
        optimizer steps them (e.g. a cost critic left out of every optimizer). Called by ``forward`` in
        training mode, looking every ``_WATCH_EVERY``-th call; reads the optimizer-step counts of
        :mod:`hcrl_torchrl.stepwatch` (no device sync)."""
        if not self.training or self.__dict__.get("_unstepped_reported", False):
            return
        calls = self.__dict__["_watch_calls"] = self.__dict__.get("_watch_calls", -1) + 1
        if calls % _WATCH_EVERY:
            return
        watch = self.__dict__.get("_param_watch")
        if watch is None:  # the parameters, once: (name, parameter, [steps, gradient ref, its version, count])
            watch = self.__dict__["_param_watch"] = [(n, p, [0, None, None, 0]) for n, p in self.named_parameters()
                                                     if p.requires_grad]
            stepwatch.watch(p for _, p, _ in watch)
        flagged = []
        steps_of = stepwatch.steps_of
        for name, p, state in watch:
            grad, steps = p.grad, steps_of(p)
            if grad is None:
                state[:] = steps, None, None, 0
                continue
            before = state[1]
            received = before is None or before() is not grad or grad._version != state[2]
            count = state[3] + 1 if received and steps == state[0] else 0
            # (a weak reference: the watch must not keep a zeroed gradient alive)
            state[:] = steps, weakref.ref(grad), grad._version, count
            if count >= self.unstepped_after:
                flagged.append(name)
        if flagged:
            self._unstepped_reported = True
            warnings.warn(
                f"{type(self).__name__}: parameters {flagged} received gradients in {self.unstepped_after} "
                "looks in a row without changing: no optimizer steps them. Add them to an optimizer (for the cost "
                "critic: the cost_qvalue_network_params / cost_critic_network parameters, next to the reward "
                "critic's)", stacklevel=3)

    @property
    def harmonic_keys(self) -> dict:
        """The keyword arguments that point :class:`~hcrl_torchrl.HarmonicGradientOptimizerWrapper` at this
        loss's two objectives: ``HarmonicGradientOptimizerWrapper(actor_optim, **loss.harmonic_keys)``."""
        return {"reward_key": list(self.reward_objective_keys), "cost_key": self.cost_objective_key}

    @property
    def actor_loss_keys(self) -> list[str]:
        """The ``loss_*`` entries that train the actor (the reward objective and the penalty): a harmonic step
        replaces their backward; every other ``loss_*`` entry is backpropagated as it is."""
        return [*self.reward_objective_keys, self.penalty_key]

    #: whether the loss carries K cost objectives (a multiplier of shape (K,), costs [..., K]); K = 1 otherwise
    supports_vector_costs = False

    def _init_lagrangian(self, multiplier, cost_limit) -> None:
        if not isinstance(multiplier, Multiplier):
            if not (isinstance(multiplier, nn.Module) and hasattr(multiplier, "update") and hasattr(multiplier, "value")):
                raise TypeError(
                    "multiplier must be a LagrangeMultiplier (any hcrl_torchrl.multipliers.Multiplier) or an "
                    f"nn.Module with update(cost_estimate, cost_limit) and .value, got {type(multiplier).__name__}"
                )
        shape = tuple(multiplier.value.shape)
        if shape in ((), (1,)):
            self.num_costs = 1
        elif len(shape) == 1 and self.supports_vector_costs:
            self.num_costs = shape[0]
        else:
            what = "a scalar multiplier or one of shape (K,) for K costs" if self.supports_vector_costs else \
                "a scalar multiplier (one cost objective)"
            raise ValueError(f"{type(self).__name__} needs {what}, got shape {shape}")
        self.multiplier = multiplier
        self.cost_limit = cost_limits(cost_limit, self.num_costs)

    def _lagrange(self, like: Tensor) -> Tensor:
        """lambda (detached, on ``like``'s device and dtype): 0-d for one cost, (K,) for K."""
        value = self.multiplier.value.detach()
        return value.reshape(() if self.num_costs == 1 else (self.num_costs,)).to(device=like.device, dtype=like.dtype)

    def update_multiplier(self, episode_cost, *, validate: bool = True) -> Tensor:
        """One multiplier step lambda <- lambda + beta (J_c - d); returns the new lambda.

        ``episode_cost`` is J_c: the average *undiscounted* episode cost of finished episodes (see
        :func:`finished_episode_cost`), in the units of ``self.cost_limit`` (paper Sec. 3, Alg. 1). It is not
        the loss's ``discounted_cost_estimate`` (a critic's discounted cost-to-go, on another scale).
        ``validate=False`` skips the finiteness check of ``episode_cost`` (a host read) for a J_c already
        checked (:class:`~hcrl_torchrl.cadence.EpisodeCostWindow`); a multiplier outside
        :class:`~hcrl_torchrl.multipliers.Multiplier` is always called without it.
        """
        if validate or not isinstance(self.multiplier, Multiplier):
            return self.multiplier.update(episode_cost, self.cost_limit)
        return self.multiplier.update(episode_cost, self.cost_limit, validate=False)

    def lagrangian(self, loss_td: TensorDictBase) -> Tensor:
        """The plain Lagrangian total: the sum of every ``loss_*`` entry (the penalty is lambda x the cost
        objective).

        ``lagrangian(loss_td).backward(); optimizer.step()`` is the naive-Lagrangian update (the
        harmonic update replaces it with :class:`~hcrl_torchrl.HarmonicGradientOptimizerWrapper` on the two
        objective keys).
        """
        total = None
        for key in loss_td.keys():
            if isinstance(key, str) and key.startswith("loss_"):
                total = loss_td.get(key) if total is None else total + loss_td.get(key)
        if total is None:
            raise KeyError(f"no loss_* entries in {list(loss_td.keys())}")
        return total
