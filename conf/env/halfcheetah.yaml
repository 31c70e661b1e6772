# SafetyHalfCheetahVelocity-v1 (hcrl_torchrl.envs.make_env id; any available id works: env.id=...)
id: SafetyHalfCheetahVelocity-v1
num_envs: 1
