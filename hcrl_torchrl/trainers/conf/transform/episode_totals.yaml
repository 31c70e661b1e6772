# episode_reward and episode_cost (hcrl_torchrl.envs.episode_totals: one RewardSum over reward and cost).
_target_: hcrl_torchrl.envs.episode_totals
reward_key: reward
cost_key: cost
