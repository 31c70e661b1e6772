# SafetyWalker2dVelocity-v1 (hcrl_torchrl.envs.make_env id; any available id works: env.id=...)
id: SafetyWalker2dVelocity-v1
num_envs: 1
