# SafetySwimmerVelocity-v1 (hcrl_torchrl.envs.make_env id; any available id works: env.id=...)
id: SafetySwimmerVelocity-v1
num_envs: 1
backend: native       # native (this library) | safety-gymnasium (the original package, Python 3.10, one env)
