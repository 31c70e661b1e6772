# MultiplierUpdateHook (hcrl_torchrl): drives the agent's multiplier cadence (hcrl_torchrl.cadence): the window of
# finished episodes' costs takes each batch; lambda steps in every update (multiplier_cadence: update, the paper's
# Algorithm 1) or once per batch (batch); logs lagrange and episode_cost (J_c) through the trainer's logger.
_target_: hcrl_torchrl.trainers.MultiplierUpdateHook
episode_cost_key: [next, episode_cost]
done_key: [next, done]
warmup: false            # true: also on the collector's random warm-up (init_random_frames)
multiplier_cadence: update   # update | batch
cost_window: null        # J_c over the last N finished episodes (0: the latest batch's); null: 10 (DSAC), 0 (PPO)
