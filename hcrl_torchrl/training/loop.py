"""The training loop both scripts run (and the benchmarks time): collect a batch, train on it, log,
evaluate and checkpoint on schedule, stop resumably at a deadline or on SIGTERM."""

from __future__ import annotations

from omegaconf import DictConfig

from .agents import make_agent
from .components import make_collector
from .run import Run

__all__ = ["train"]


def train(cfg: DictConfig, algorithm: str, run_dir=None) -> dict | None:
    """Run (or resume, with ``cfg.resume``) one training run of ``algorithm`` (``"dsac"`` or ``"ppo"``) in
    Hydra's output directory (or ``run_dir``).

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
    for data in run.iterate(collector):
        run.log(agent.train_on_batch(data, run.frames), data)
        if run.collects_in_workers:
            collector.update_policy_weights_()             # the workers' policies take the new weights
        if run.due("eval"):
            run.evaluate(agent.policy, eval_env)
        stop = run.stop_requested()                    # deadline or SIGTERM: resumable, not finished
        if run.due("checkpoint") or stop:
            run.save(agent)
        if stop:
            collector.shutdown()
            print(f"stopped at {run.frames} frames; resume with resume={run.dir}")
            return None
    collector.shutdown()
    run.save(agent)
    result = run.finish(agent.policy, eval_env)
    print(f"TAR {result['TAR']:.2f}  cost {result['cost']:.2f}  ({result['frames']} frames) -> {run.dir}")
    return result
