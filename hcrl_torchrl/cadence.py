"""When the multiplier steps, and on which cost signal: :class:`EpisodeCostWindow` and :class:`MultiplierCadence`.

The dual step lambda <- lambda + beta (J_c - d) needs two choices the losses do not make:

* **J_c**, the cost signal, in the units of the cost limit d: the mean *undiscounted* cost of finished training
  episodes. :class:`EpisodeCostWindow` holds it: ``size=0`` averages the episodes that ended in the latest
  collected batch (none ended: no J_c, no step); ``size=N`` the last N episodes that ended, across batches
  (OmniSafe 0.5's ``Metrics/EpCost`` with ``window_lens`` N: 100 for PPOLag, 10 for SACLag).
* **the cadence**, how often lambda steps on it (:data:`CADENCES`):

  - ``"update"``: once per gradient update, before the update's losses read lambda: the paper's Algorithm 1,
    whose every iteration computes g_r and g_c, steps lambda, then the policy. DSAC's iteration is one critic
    update (with the actor every ``policy_delay``-th); PPO's is one minibatch update, the step at which PPO-HLag
    computes g_r, g_c and the harmonic gradient. J_c changes only when a batch brings finished episodes, so
    within a batch lambda takes as many steps on one J_c as the batch has updates (DSAC at one update per env
    step: 1,000 a batch; PPO at the paper's settings: 3,130);
  - ``"batch"``: once per collected batch, after its updates (0.1's behaviour, and OmniSafe's PPOLag / CPPOPID,
    which step once per 20,000-step epoch).

The window's state (its episode costs and their count) is part of the agent's checkpoint, so a resumed run
steps lambda on the same J_c as the run it continues.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase
from torch import Tensor, nn

from .objectives.common import finished_episode_cost, finished_episode_costs
from .validation import check_choice, check_number

__all__ = ["CADENCES", "EpisodeCostWindow", "MultiplierCadence"]

CADENCES = ("update", "batch")


class EpisodeCostWindow(nn.Module):
    """J_c: the mean undiscounted cost of the last ``size`` finished episodes (``size=0``: of the episodes that
    ended in the latest batch).

    :meth:`observe` takes each collected batch (episode costs are read where ``done`` is set, in the order the
    episodes ended); :attr:`value` is J_c, a 0-d tensor (``num_costs`` > 1: one mean per component, shape (K,)),
    or None while no episode counts. A non-finite episode
    cost is refused, naming it, before anything is stored, so J_c is finite whenever it exists.

    Example:
        >>> from tensordict import TensorDict
        >>> window = EpisodeCostWindow(size=2)
        >>> batch = TensorDict({"next": {"done": torch.tensor([[True], [False], [True]]),
        ...                              "episode_cost": torch.tensor([[4.0], [1.0], [8.0]])}}, [3])
        >>> window.observe(batch), float(window.value)
        (2, 6.0)
    """

    def __init__(self, size: int = 0, *, num_costs: int = 1, episode_cost_key=("next", "episode_cost"),
                 done_key=("next", "done")) -> None:
        super().__init__()
        self.size = check_number("cost_window", size, low=0, integer=True)
        self.num_costs = check_number("num_costs", num_costs, low=1, integer=True)
        self.episode_cost_key, self.done_key = episode_cost_key, done_key
        # oldest first, the last `count` valid; one column per cost component when there are several
        self.register_buffer("costs", torch.zeros(max(self.size, 1), *(() if num_costs == 1 else (num_costs,))))
        self.count = 0
        self._value: Tensor | None = None

    @property
    def value(self) -> Tensor | None:
        """J_c (0-d, on the window's device), or None while no episode counts."""
        return self._value

    def observe(self, data: TensorDictBase) -> int:
        """Take the episodes that ended in ``data``; returns how many did (one host read per batch)."""
        if self.size == 0:  # the batch's own episodes, averaged as finished_episode_cost always has
            mean = finished_episode_cost(data, self.episode_cost_key, self.done_key)
            if mean is None:
                self.count, self._value = 0, None
                return 0
            self._check_finite(mean.reshape(-1))
            self.costs[0] = mean
            self.count = 1
            self._value = self.costs[0]
            return int((data.get(self.done_key)).sum())
        ended = finished_episode_costs(data, self.episode_cost_key, self.done_key).to(self.costs)
        if len(ended):
            self._check_finite(ended)
            self.costs.copy_(torch.cat([self.costs, ended])[-self.size:])
            self.count = min(self.count + len(ended), self.size)
            self._refresh()
        return len(ended)

    def _check_finite(self, costs: Tensor) -> None:
        if not bool(torch.isfinite(costs).all()):
            raise ValueError(f"finished episodes' costs must be finite, got {costs.tolist()[:8]}; the cost window "
                             "and lambda were not changed (check the cost pipeline)")

    def _refresh(self) -> None:
        self._value = self.costs[-self.count:].mean(0) if self.count else None

    def get_extra_state(self) -> dict[str, Any]:
        return {"count": self.count, "size": self.size}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        if state["size"] != self.size:
            raise ValueError(f"the checkpoint's cost window holds {state['size']} episodes, this one {self.size}")
        self.count = int(state["count"])
        if self.size == 0:
            self._value = self.costs[0] if self.count else None
        else:
            self._refresh()

    def extra_repr(self) -> str:
        return f"size={self.size}, count={self.count}"


class MultiplierCadence:
    """Steps a Lagrangian loss's multiplier at its cadence on its window's J_c.

    The agents (and the TorchRL Trainer path's :class:`~hcrl_torchrl.trainers.MultiplierUpdateHook`) call
    :meth:`observe` with every batch they collect (before its updates), :meth:`on_update` before each gradient
    update, and :meth:`on_batch` after a batch's updates; the cadence decides which of the two steps.

    Args:
        loss: a loss with ``update_multiplier(J_c)`` and ``multiplier`` (the Lagrangian losses).
        cadence: ``"update"`` or ``"batch"`` (:data:`CADENCES`).
        window: the J_c source, an :class:`EpisodeCostWindow` or its size.
    """

    def __init__(self, loss, cadence: str = "batch", window: EpisodeCostWindow | int = 0) -> None:
        self.loss = loss
        self.cadence = check_choice("multiplier_cadence", cadence, CADENCES)
        self.window = window if isinstance(window, EpisodeCostWindow) else \
            EpisodeCostWindow(window, num_costs=getattr(loss, "num_costs", 1))
        multiplier = getattr(loss, "multiplier", None)
        if multiplier is not None:
            device = multiplier.value.device
            self.window.to(device)
        self.steps = 0

    def observe(self, data: TensorDictBase) -> int:
        """The window takes the batch's finished episodes; returns their count."""
        return self.window.observe(data)

    def step(self) -> Tensor:
        """One multiplier step on J_c (none while there is no J_c); returns lambda."""
        cost = self.window.value
        if cost is None:
            return self.loss.multiplier.value
        self.steps += 1
        return self.loss.update_multiplier(cost, validate=False)  # J_c was checked as the window took it

    def constraint_active(self) -> bool:
        """Whether the constraint is active: J_c > d (for any of K constraints), or no J_c yet (one host read;
        call once per batch)."""
        cost = self.window.value
        if cost is None:
            return True
        limit = torch.as_tensor(self.loss.cost_limit, dtype=cost.dtype, device=cost.device)
        return bool((cost > limit).any())

    def on_update(self) -> None:
        """Before a gradient update: the step of the ``update`` cadence."""
        if self.cadence == "update":
            self.step()

    def on_batch(self) -> Tensor:
        """After a batch's updates: the step of the ``batch`` cadence; returns lambda."""
        if self.cadence == "batch":
            return self.step()
        return self.loss.multiplier.value

    def state_dict(self) -> dict[str, Any]:
        return {"window": self.window.state_dict(), "steps": self.steps}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.window.load_state_dict(state["window"])
        self.steps = int(state["steps"])
