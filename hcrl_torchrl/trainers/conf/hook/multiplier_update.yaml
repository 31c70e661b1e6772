# MultiplierUpdateHook (hcrl_torchrl): loss.update_multiplier(J_c) once per collected batch, J_c the mean cost of
# the episodes that ended in it; logs lagrange and episode_cost through the trainer's logger.
_target_: hcrl_torchrl.trainers.MultiplierUpdateHook
episode_cost_key: [next, episode_cost]
done_key: [next, done]
warmup: false            # true: also on the collector's random warm-up (init_random_frames)
