"""``MultiplierUpdateHook``: the multiplier's dual step in TorchRL's Trainer, fed by finished episodes' cost."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from tensordict import TensorDictBase
from torchrl.trainers import TrainerHookBase

from ..objectives.common import finished_episode_cost

__all__ = ["MultiplierUpdateHook"]


def _key(key):
    """Hydra gives nested keys as lists; TensorDict wants tuples."""
    return tuple(key) if isinstance(key, Sequence) and not isinstance(key, str) else key


class MultiplierUpdateHook(TrainerHookBase):
    """``loss.update_multiplier(J_c)`` once per collected batch, J_c the mean undiscounted cost of the episodes that
    ended in it (:func:`~hcrl_torchrl.finished_episode_cost`; no step when none ended).

    Registered at ``batch_process`` (the update, before the batch's optimisation steps) and ``pre_steps_log``
    (``lagrange`` and, when an episode ended, ``episode_cost``, through the trainer's logger). Batches of the
    collector's random warm-up (``init_random_frames``) do not move the multiplier unless ``warmup=True``
    (paper Alg. 1 updates it from the policy's episodes only).

    Args:
        episode_cost_key: the running episode cost (``make_env`` envs write ``episode_cost``; elsewhere a
            ``RewardSum(in_keys=["cost"], out_keys=["episode_cost"])`` transform, the ``transform: episode_cost``
            entry).
        done_key: where episodes end.
        warmup: also update on the random warm-up's batches.
    """

    def __init__(self, episode_cost_key=("next", "episode_cost"), done_key=("next", "done"), *,
                 warmup: bool = False) -> None:
        self.episode_cost_key = _key(episode_cost_key)
        self.done_key = _key(done_key)
        self.warmup = bool(warmup)
        self.updates = 0
        self._trainer = None
        self._last: dict[str, float] = {}

    def register(self, trainer, name: str = "multiplier_update") -> None:
        if not hasattr(trainer.loss_module, "update_multiplier"):
            raise TypeError(f"MultiplierUpdateHook needs a loss with update_multiplier (a Lagrangian loss), got "
                            f"{type(trainer.loss_module).__name__}")
        self._trainer = trainer
        trainer.register_op("batch_process", self.update)
        trainer.register_op("pre_steps_log", self.log)
        trainer.register_module(name, self)

    def _in_warmup(self) -> bool:
        trainer = self._trainer
        random_frames = getattr(trainer.collector, "init_random_frames", None) or 0
        return trainer.collected_frames < random_frames  # frames counted before this batch

    def update(self, batch: TensorDictBase | None) -> None:
        """The multiplier step on ``batch`` (returns None: the batch goes on unchanged)."""
        self._last = {}
        if batch is None or (self._in_warmup() and not self.warmup):
            return None
        episode_cost = finished_episode_cost(batch, self.episode_cost_key, self.done_key)
        if episode_cost is None:
            return None
        self._trainer.loss_module.update_multiplier(episode_cost)
        self.updates += 1
        self._last = {"episode_cost": float(episode_cost)}
        return None

    def log(self, batch: TensorDictBase | None) -> dict[str, float]:
        lagrange = float(self._trainer.loss_module.multiplier.value.reshape(-1)[0])
        return {"lagrange": lagrange, **self._last}

    def __call__(self, batch: TensorDictBase | None) -> None:
        return self.update(batch)

    def state_dict(self) -> dict[str, Any]:
        return {"updates": self.updates}  # the multiplier itself is in the loss module's state

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.updates = int(state_dict.get("updates", 0))
