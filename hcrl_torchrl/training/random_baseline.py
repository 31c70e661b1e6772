"""The uniform-random policy's TAR and cost, under the trained runs' own evaluation protocol.

What a trained run's final evaluation does, done with a random policy: :class:`~.run.Run` seeds the global
RNGs with ``seed`` and builds the evaluation env seeded ``seed + 10_000`` (``Run.make_envs``), and
``Run.finish`` evaluates ``eval_episodes`` episodes of at most 1,000 steps (``run.evaluate``) and writes
``eval.json`` (``frames`` 0, ``algorithm`` ``"random"``). The policy draws each action uniformly from the
env's action spec (TorchRL's ``RandomPolicy``, on torch's generator, so seeded by ``Run``). Nothing of the
protocol is re-implemented here: a change to it reaches the baseline too.
"""

from __future__ import annotations

from omegaconf import DictConfig, open_dict
from torchrl.envs.utils import RandomPolicy

from .run import Run

__all__ = ["ALGORITHM", "evaluate_random"]

ALGORITHM = "random"


def evaluate_random(cfg: DictConfig, run_dir=None) -> dict:
    """Evaluate the random policy on ``cfg.env`` with ``cfg``'s seed and ``eval_episodes``; writes
    ``config.yaml`` and ``eval.json`` into the run directory (Hydra's, or ``run_dir``) and returns the result.
    ``cfg`` is a training script's config (its training keys are checked, then unused)."""
    with open_dict(cfg):
        cfg.logger.backend = "none"  # nothing is logged over time: the one evaluation is eval.json
    run = Run(cfg, cfg.algorithm.name, run_dir)  # a fresh run dir (refuses a used one), its seeding and lock
    _, eval_env = run.make_envs()
    run.algorithm = ALGORITHM  # what eval.json names: the report's "Random (uniform)" row
    result = run.finish(RandomPolicy(eval_env.full_action_spec), eval_env)
    eval_env.close()
    print(f"random policy on {cfg.env.id}, seed {cfg.seed}: TAR {result['TAR']:.2f} ± {result['TAR_std']:.2f}, "
          f"cost {result['cost']:.2f} ({result['episodes']} episodes) -> {run.dir}")
    return result
