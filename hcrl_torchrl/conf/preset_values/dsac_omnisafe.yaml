# @package _global_
# OmniSafe 0.5 SACLag / SACPID (omnisafe/configs/off-policy/SACLag.yaml, SACPID.yaml): cost limit 25, lambda
# stepped in every update on the mean cost of the last 10 finished episodes (window_lens). OmniSafe also holds
# lambda until epoch 100 (warmup_epochs, 200k env steps); here it moves from the end of the random warm-up.
cost_limit: 25.0
multiplier_cadence: update
cost_window: 10
