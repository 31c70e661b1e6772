"""``AgentOptimizationStepper``: TorchRL's Trainer step as the agent's own update (one implementation of each)."""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.trainers import OptimizationStepper

from ..training.agents import PPOAgent, SACAgent

__all__ = ["AgentOptimizationStepper"]


def _scalars(metrics: dict) -> dict[str, torch.Tensor]:
    """The metrics as 0-d float tensors under logger-safe names (``harmonic/cos`` -> ``harmonic_cos``); a vector
    (one value per cost component, K costs) as ``<name>_<k>``."""
    out = {}
    for key, value in metrics.items():
        value, name = torch.as_tensor(value).detach().float(), key.replace("/", "_")
        if value.numel() == 1:
            out[name] = value.reshape(())
        else:
            out.update({f"{name}_{k}": v for k, v in enumerate(value.reshape(-1))})
    return out


class AgentOptimizationStepper(OptimizationStepper):
    """One Trainer optimization step = one update of the trainer's agent (``trainer.agent``):

    * :class:`~hcrl_torchrl.training.SACAgent`: :meth:`~hcrl_torchrl.training.SACAgent.gradient_step` (critics every
      iteration; actor, temperature and targets every ``policy_delay``-th; the ``update`` cadence's multiplier step),
      then, with a prioritized sampler, the sampled transitions' priorities set from the reward critics' TD error
      (``updates_replay_priority``: TorchRL's Trainer has no post-loss hook with a stepper);
    * :class:`~hcrl_torchrl.training.PPOAgent`: :meth:`~hcrl_torchrl.training.PPOAgent.minibatch_step` on the
      minibatch (its advantages computed on the whole batch).

    Once per collected batch (``pre_optim_steps``) the agent's learning-rate and multiplier-rate schedules are set at
    ``trainer.collected_frames / trainer.schedule_frames``, as the scripts set them before a batch's updates.
    The returned metrics are the update's (``harmonic/cos`` logged as ``harmonic_cos``). DSAC's actor metrics
    (``loss_actor``, ``actor_cost``, ``loss_alpha``, ``alpha``, the harmonic statistics) exist on the actor's
    iterations only: their means over a batch's actor iterations are logged once per batch
    (``post_optim_complete_log``), the critics' with TorchRL's per-batch average of the returned losses.
    """

    updates_replay_priority = True

    def __init__(self) -> None:
        self._actor_sums: dict[str, torch.Tensor] = {}
        self._actor_count = 0

    def register(self, trainer, name: str = "optimization_stepper") -> None:
        agent = getattr(trainer, "agent", None)
        if not isinstance(agent, (SACAgent, PPOAgent)):
            raise TypeError("AgentOptimizationStepper steps a trainer's agent (trainer: lagrangian_sac / "
                            f"lagrangian_ppo), got a {type(trainer).__name__} with agent={type(agent).__name__}")
        super().register(trainer, name)
        trainer.register_op("pre_optim_steps", self.schedule)
        if isinstance(agent, SACAgent):
            trainer.register_op("post_optim_complete_log", self.actor_metrics)

    def schedule(self) -> None:
        """The agent's schedules at the run's fraction (frames collected so far over the schedule's horizon)."""
        trainer = self._trainer
        trainer.agent.schedule(trainer.collected_frames / trainer.schedule_frames)

    def step(self, trainer, sub_batch: TensorDictBase) -> TensorDictBase:
        agent = trainer.agent
        if isinstance(agent, SACAgent):
            index = sub_batch.get("index", None) if agent._prioritized else None
            metrics = agent.gradient_step(sub_batch)
            if index is not None:  # SACAgent.train_on_batch's priority update, after the same step
                agent.replay_buffer.update_priority(index, sub_batch.get(agent.loss.tensor_keys.priority))
            actor = {k: v.detach() for k, v in metrics.items() if not k.startswith("loss_qvalue")}
            if actor:
                for key, value in actor.items():
                    self._actor_sums[key] = self._actor_sums.get(key, 0.0) + value
                self._actor_count += 1
            metrics = {k: v for k, v in metrics.items() if k.startswith("loss_qvalue")}
        else:
            metrics = agent.minibatch_step(sub_batch, actor=True)
        return TensorDict(_scalars(metrics), [])

    def actor_metrics(self, optim_steps, average_losses):
        """The means of DSAC's actor metrics over the batch's actor iterations (None when it had none)."""
        if not self._actor_count:
            return None
        out = {k: float(v) / self._actor_count for k, v in _scalars(self._actor_sums).items()}
        self._actor_sums, self._actor_count = {}, 0
        return out

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        return None
