# SafetyCarGoal1-v0 (native Goal level 1; hcrl_torchrl.envs.make_env id)
id: SafetyCarGoal1-v0
num_envs: 1
backend: native       # native (this library) | safety-gymnasium (the original package, Python 3.10, one env)
