# SafetySwimmerVelocity-v1 (hcrl_torchrl.envs.make_env id; any available id works: env.id=...)
id: SafetySwimmerVelocity-v1
num_envs: 1
