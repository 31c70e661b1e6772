"""The training loop both scripts run (and the benchmarks time): collect a batch, train on it, log,
evaluate and checkpoint on schedule, stop resumably at a deadline or on SIGTERM."""

from __future__ import annotations

from collections.abc import Sequence

from omegaconf import DictConfig

from .agents import make_agent
from .components import make_collector
from .hooks import LoopHook
from .run import Run

__all__ = ["train"]


def train(cfg: DictConfig, algorithm: str, run_dir=None, hooks: Sequence[LoopHook] = ()) -> dict | None:
    """Run (or resume, with ``cfg.resume``) one training run of ``algorithm`` (``"dsac"`` or ``"ppo"``) in
    Hydra's output directory (or ``run_dir``), calling each of ``hooks`` (:class:`LoopHook`) at the loop's points.

    Returns the final evaluation (also written to ``eval.json``), or ``None`` when the run stopped early
    (``stop_at`` or SIGTERM: checkpointed, resumable) or had already finished.
    """
    run = Run(cfg, algorithm, run_dir)                 # checks the config; makes or resumes the run dir
    if run.finished:                                   # resume= of a run that already ended: nothing to do
        return None
    env, eval_env = run.make_envs()
    agent = make_agent(cfg, algorithm, env, run.device)  # networks, losses, optimizers, multiplier, buffer
    run.restore(agent)
    collector = make_collector(cfg, env, agent.exploration_policy, run.frames_left, run.device,
                               init_random_frames=agent.random_frames(run.frames),  # no second warm-up
                               env_factory=run.env_factory() if run.collects_in_workers else None)
    result = _loop(run, agent, collector, eval_env, _Hooks(hooks))
    if result is not None:
        print(f"TAR {result['TAR']:.2f}  cost {result['cost']:.2f}  ({result['frames']} frames) -> {run.dir}")
    return result


class _Hooks:
    """Every hook's method at each point, in order."""

    def __init__(self, hooks: Sequence[LoopHook]) -> None:
        bad = [h for h in hooks if not isinstance(h, LoopHook)]
        if bad:
            raise TypeError(f"hooks must be LoopHook instances, got {bad!r}")
        self.hooks = list(hooks)

    def __getattr__(self, point: str):
        methods = [getattr(h, point) for h in self.hooks]
        return lambda *args: [m(*args) for m in methods]


def _loop(run: Run, agent, collector, eval_env, hooks: _Hooks) -> dict | None:
    hooks.start(run, agent)
    for data in run.iterate(collector):
        hooks.batch(run, data)
        metrics = agent.train_on_batch(data, run.frames)
        run.log(metrics, data)
        hooks.trained(run, data, metrics)
        if run.collects_in_workers:
            collector.update_policy_weights_()             # the workers' policies take the new weights
        if run.due("eval"):
            hooks.before_eval(run)
            hooks.evaluated(run, run.evaluate(agent.policy, eval_env))
        stop = run.stop_requested()                    # deadline or SIGTERM: resumable, not finished
        if run.due("checkpoint") or stop:
            run.save(agent)
            hooks.checkpointed(run)
        if stop:
            collector.shutdown()
            print(f"stopped at {run.frames} frames; resume with resume={run.dir}")
            hooks.end(run, None)
            return None
    collector.shutdown()
    run.save(agent)
    hooks.checkpointed(run)
    hooks.before_eval(run)
    result = run.finish(agent.policy, eval_env)
    hooks.evaluated(run, result)
    hooks.end(run, result)
    return result
