"""DSAC-HLag (paper Alg. 1 on DSAC-T) and, by ``constraint=``, DSAC, DSAC-Lag and DSAC-PIDLag.

    python sota-implementations/dsac_hlag.py preset=quick
    python sota-implementations/dsac_hlag.py -m rho0=0.1,0.5,0.9 env=halfcheetah
"""

import hydra

from hcrl_torchrl.training import Run, SACAgent, make_collector, make_replay_buffer


@hydra.main(config_path="../conf", config_name="dsac_hlag", version_base="1.3")
def main(cfg):
    run = Run(cfg, algorithm="dsac")                 # checks the config; makes or resumes the run dir
    if run.finished:                                  # resume= of a run that already ended: nothing to do
        return
    env, eval_env = run.make_envs()
    agent = SACAgent(cfg, env, run.device)            # actor, DSAC-T reward and cost critics, multiplier
    buffer = make_replay_buffer(cfg, run.device)
    run.restore(agent, buffer)
    warmup = max(cfg.init_random_frames - run.frames, 0)  # a resumed run does not warm up again
    collector = make_collector(cfg, env, agent.policy, run.frames_left, run.device, init_random_frames=warmup)
    for data in run.iterate(collector):
        buffer.extend(data.reshape(-1))
        metrics = {}
        if run.frames >= cfg.init_random_frames:
            agent.schedule(run.frames / cfg.total_frames)
            for _ in range(max(data.numel() // cfg.frames_per_update, 1)):
                metrics.update(agent.update(buffer.sample()))  # critics; actor (harmonic step) every 2nd
        lam = None
        if run.frames >= cfg.init_random_frames or cfg.multiplier_warmup:
            lam = agent.update_multiplier(data)             # lambda <- lambda + beta (J_c - d)
        run.log({**metrics, "lagrange": float(agent.loss.multiplier.value)} if lam is None
                else {**metrics, "lagrange": lam}, data)
        if run.due("eval"):
            run.evaluate(agent.policy, eval_env)
        stop = run.stop_requested()                         # deadline or SIGTERM: resumable, not finished
        if run.due("checkpoint") or stop:
            run.save(agent, buffer)
        if stop:
            collector.shutdown()
            print(f"stopped at {run.frames} frames; resume with resume={run.dir}")
            return
    collector.shutdown()
    run.save(agent, buffer)
    result = run.finish(agent.policy, eval_env)
    print(f"TAR {result['TAR']:.2f}  cost {result['cost']:.2f}  ({result['frames']} frames) -> {run.dir}")


if __name__ == "__main__":
    main()
