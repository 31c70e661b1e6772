# Every hcrl_torchrl task by its Safety-Gymnasium id (hcrl_torchrl.envs.available_envs()), with ("next", "cost")
# in the reward spec and the running episode_reward / episode_cost; num_envs > 1: batched worlds in one env.
_target_: hcrl_torchrl.envs.make_env
name: SafetyHopperVelocity-v1
seed: 0
num_envs: 1
device: cpu
backend: native          # native | safety-gymnasium (the original package) | auto
vectorize: vector        # num_envs > 1: vector (one env stepping all worlds) | serial | parallel
