"""``MultiplierUpdateHook``: the agent's multiplier cadence driven from TorchRL's Trainer."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from tensordict import TensorDictBase
from torchrl.trainers import TrainerHookBase

from ..cadence import CADENCES, EpisodeCostWindow, MultiplierCadence
from ..validation import check_bool, check_choice, check_number

__all__ = ["MultiplierUpdateHook"]


def _key(key):
    """Hydra gives nested keys as lists; TensorDict wants tuples."""
    return tuple(key) if isinstance(key, Sequence) and not isinstance(key, str) else key


def _per_component(name: str, value) -> dict[str, float]:
    """``{name: v}`` for one cost; ``{name_k: v_k}`` for each of K cost components."""
    values = value.reshape(-1).tolist()
    return {name: values[0]} if len(values) == 1 else {f"{name}_{k}": v for k, v in enumerate(values)}


class MultiplierUpdateHook(TrainerHookBase):
    """The multiplier's cadence (:class:`~hcrl_torchrl.cadence.MultiplierCadence`) on TorchRL's Trainer, the SAME
    object as the trainer's agent's, so lambda moves exactly as in the scripts:

    * each collected batch, before its updates (``pre_steps_log``, once the batch's frames are counted), the
      episode-cost window takes the batch's finished episodes (``observe``);
    * ``multiplier_cadence: update`` (the paper's Algorithm 1): lambda steps inside each of the agent's updates
      (``gradient_step`` / ``minibatch_step``), nothing here; ``batch``: one step after the batch's updates
      (``post_steps``, ``on_batch``);
    * DSAC's random warm-up batches (the run's frames, this batch's included, below ``init_random_frames``)
      neither feed the window nor step lambda unless ``warmup: true`` (paper Alg. 1: the policy's episodes only).

    ``lagrange`` (after the batch's updates) and ``episode_cost`` (J_c, while the window has one) are logged
    through the trainer's logger.

    Args:
        episode_cost_key: the running episode cost (``make_env`` envs write ``episode_cost``; elsewhere a
            ``RewardSum(in_keys=["cost"], out_keys=["episode_cost"])`` transform, the ``transform: episode_cost``
            entry).
        done_key: where episodes end.
        warmup: also feed the window and step on the random warm-up's batches.
        multiplier_cadence: ``update`` or ``batch``.
        cost_window: J_c over the last N finished episodes (0: the latest batch's episodes); null: the scripts'
            default, 10 for DSAC (conf/dsac_hlag.yaml), 0 for PPO (conf/ppo_hlag.yaml).
    """

    def __init__(self, episode_cost_key=("next", "episode_cost"), done_key=("next", "done"), *,
                 warmup: bool = False, multiplier_cadence: str = "update", cost_window: int | None = None) -> None:
        self.episode_cost_key = _key(episode_cost_key)
        self.done_key = _key(done_key)
        self.warmup = check_bool("warmup", warmup)
        self.multiplier_cadence = check_choice("multiplier_cadence", multiplier_cadence, CADENCES)
        self.cost_window = None if cost_window is None else check_number("cost_window", cost_window, low=0,
                                                                         integer=True)
        self.cadence: MultiplierCadence | None = None
        self._trainer = None
        self._observed = False

    def make_cadence(self, loss, default_window: int) -> MultiplierCadence:
        """The cadence the trainer's agent and this hook share (built by the trainer with its agent)."""
        size = default_window if self.cost_window is None else self.cost_window
        window = EpisodeCostWindow(size, num_costs=getattr(loss, "num_costs", 1), episode_cost_key=self.episode_cost_key,
                                   done_key=self.done_key)
        self.cadence = MultiplierCadence(loss, self.multiplier_cadence, window)
        return self.cadence

    def register(self, trainer, name: str = "multiplier_update") -> None:
        agent = getattr(trainer, "agent", None)
        if self.cadence is None or getattr(agent, "cadence", None) is not self.cadence:
            raise TypeError("MultiplierUpdateHook drives the multiplier cadence of a trainer's agent: register it "
                            "through trainer: lagrangian_sac / lagrangian_ppo (their `hooks`), got "
                            f"{type(trainer).__name__}")
        self._trainer = trainer
        trainer.register_op("pre_steps_log", self.observe)
        trainer.register_op("post_steps", self.on_batch)
        trainer.register_op("post_steps_log", self.log)
        trainer.register_module(name, self)

    def _active(self) -> bool:
        trainer = self._trainer
        random_frames = getattr(trainer.collector, "init_random_frames", None) or 0
        return self.warmup or trainer.collected_frames >= random_frames  # frames counted with this batch

    def observe(self, batch: TensorDictBase | None) -> dict[str, float] | None:
        """The window takes the batch's finished episodes (returns the new J_c to log, if any)."""
        self._observed = batch is not None and self._active()
        if not self._observed:
            return None
        if self.cadence.observe(batch) and self.cadence.window.value is not None:
            return _per_component("episode_cost", self.cadence.window.value)
        return None

    def on_batch(self) -> None:
        """The ``batch`` cadence's step after the batch's updates."""
        if self._observed:
            self.cadence.on_batch()

    def log(self, batch: TensorDictBase | None) -> dict[str, float]:
        return _per_component("lagrange", self.cadence.loss.multiplier.value)

    def __call__(self, batch: TensorDictBase | None) -> dict[str, float] | None:
        return self.observe(batch)

    def state_dict(self) -> dict[str, Any]:
        return {}  # the window and the step count are the agent's (its checkpoint holds the cadence)

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        return None
