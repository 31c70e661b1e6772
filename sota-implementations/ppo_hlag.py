"""PPO-HLag and, by ``constraint=``, PPO, PPO-Lag, PPO-PIDLag and the baselines RCPO, IPO and CPO.

    python sota-implementations/ppo_hlag.py preset=quick
"""

import hydra

from hcrl_torchrl.training import Run, make_collector, make_onpolicy_agent


@hydra.main(config_path="../conf", config_name="ppo_hlag", version_base="1.3")
def main(cfg):
    run = Run(cfg, algorithm="ppo")                  # checks the config; makes or resumes the run dir
    if run.finished:                                  # resume= of a run that already ended: nothing to do
        return
    env, eval_env = run.make_envs()
    agent = make_onpolicy_agent(cfg, env, run.device)     # PPO (any multiplier rule) or CPO
    run.restore(agent)
    collector = make_collector(cfg, env, agent.policy, run.frames_left, run.device)
    for data in run.iterate(collector):
        agent.schedule(run.frames / cfg.total_frames)
        metrics = agent.update(data)                        # reward and cost GAE, epochs of minibatches
        lam = agent.update_multiplier(data)
        run.log({**metrics, "lagrange": float(agent.loss.multiplier.value) if lam is None else lam}, data)
        if run.due("eval"):
            run.evaluate(agent.policy, eval_env)
        stop = run.stop_requested()                         # deadline or SIGTERM: resumable, not finished
        if run.due("checkpoint") or stop:
            run.save(agent)
        if stop:
            collector.shutdown()
            print(f"stopped at {run.frames} frames; resume with resume={run.dir}")
            return
    collector.shutdown()
    run.save(agent)
    result = run.finish(agent.policy, eval_env)
    print(f"TAR {result['TAR']:.2f}  cost {result['cost']:.2f}  ({result['frames']} frames) -> {run.dir}")


if __name__ == "__main__":
    main()
