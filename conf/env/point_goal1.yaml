# SafetyPointGoal1-v0 (native Goal level 1; hcrl_torchrl.envs.make_env id)
id: SafetyPointGoal1-v0
num_envs: 1
