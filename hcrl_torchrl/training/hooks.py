"""Hooks into the training loop (:func:`~hcrl_torchrl.training.train`): logging, timing and evaluation without
patching the loop. A hook is a :class:`LoopHook` whose methods the loop calls at fixed points, in the order the
hooks were given; the base class's methods do nothing, so a hook overrides only what it needs."""

from __future__ import annotations

import time

from tensordict import TensorDictBase

__all__ = ["LoopHook", "PhaseTimer"]


class LoopHook:
    """The loop's points, each called with the :class:`~hcrl_torchrl.training.Run` (frames, dir, logger):

    ``start(run, agent)`` before the first batch is collected; ``batch(run, data)`` when a batch arrives, before
    the agent trains on it; ``trained(run, data, metrics)`` after ``agent.train_on_batch`` (its metrics, already
    logged); ``before_eval(run)`` / ``evaluated(run, result)`` around a scheduled evaluation;
    ``checkpointed(run)`` after a checkpoint; ``end(run, result)`` last (the final evaluation, or None when the
    session stopped at a deadline or SIGTERM, resumable)."""

    def start(self, run, agent) -> None: ...

    def batch(self, run, data: TensorDictBase) -> None: ...

    def trained(self, run, data: TensorDictBase, metrics: dict) -> None: ...

    def before_eval(self, run) -> None: ...

    def evaluated(self, run, result: dict) -> None: ...

    def checkpointed(self, run) -> None: ...

    def end(self, run, result: dict | None) -> None: ...


class PhaseTimer(LoopHook):
    """Wall seconds per phase of the loop: ``collect`` (from the loop's start, or the end of the previous
    batch's work, to the next batch's arrival: the collector's stepping and the policy's forward), ``update``
    (``train_on_batch``), ``eval``, and ``first_update`` (the first batch's, e.g. the one that compiles)."""

    def __init__(self) -> None:
        self.seconds = {"collect": 0.0, "update": 0.0, "eval": 0.0}
        self.first_update: float | None = None
        self.batches = 0
        self._mark: float | None = None

    def _lap(self) -> float:
        now = time.perf_counter()
        elapsed, self._mark = now - self._mark, now
        return elapsed

    def start(self, run, agent) -> None:
        self._mark = time.perf_counter()

    def batch(self, run, data) -> None:
        self.seconds["collect"] += self._lap()

    def trained(self, run, data, metrics) -> None:
        seconds = self._lap()
        self.seconds["update"] += seconds
        self.first_update = seconds if self.first_update is None else self.first_update
        self.batches += 1

    def before_eval(self, run) -> None:
        self._lap()  # logging between the update and the evaluation counts nowhere

    def evaluated(self, run, result) -> None:
        self.seconds["eval"] += self._lap()

    def checkpointed(self, run) -> None:
        self._lap()
