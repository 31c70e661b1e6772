# The running episode cost the multiplier hook reads: RewardSum over the cost (after cost_to_reward).
_target_: torchrl.envs.RewardSum
in_keys: [cost]
out_keys: [episode_cost]
